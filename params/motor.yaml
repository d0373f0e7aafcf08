# The motor node: ros2 run blimp_snn_ros motor --ros-args --params-file params/motor.yaml
# Pin mapping for the Raspberry Pi Zero 2 W: the motors on the SoC's two hardware PWM
# channels (dtoverlay=pwm-2chan,pin=12,func=4,pin2=13,func2=4 -> pwmchip0 channels 0, 1),
# the servo on a second PWM chip (e.g. a PCA9685 on I2C, kernel driver pca9685-pwm ->
# pwmchip1), the thrust-direction line on GPIO 17 (global number 512 + 17 on 6.x kernels).
motor:
  ros__parameters:
    backend: sim                  # sim (publishes actuator_state) | pwm (sysfs)
    watchdog_timeout_s: 0.5       # no command this long -> thrust zero, s
    output_rate_hz: 50.0          # sequencer / output update rate, Hz
    deadzone_v: 0.1               # |u| below gives no thrust, V
    u_max_v: 3.3                  # saturation = 100 % duty, V
    # servo_reversal_time_s: from actuator.servo_reversal_time_s of params/blimp.yaml (the
    # one definition); set it here or with -p servo_reversal_time_s:=0.8 for another servo
    sysfs_root: /sys
    motor_pwm_chip: 0
    motor_channels: [0, 1]        # motor A, motor B
    motor_pwm_frequency_hz: 20000.0
    servo_pwm_chip: 1
    servo_channel: 0
    servo_up_us: 1000.0           # pulse width with the rotors pushing up, us
    servo_down_us: 2000.0         # pulse width after the 180-degree turn, us
    direction_gpio: 529           # 512 + GPIO17; -1 = no direction line
