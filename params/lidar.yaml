# TFmini S driver (blimp_snn_ros/nodes/lidar.py). Use with:
#   lidar --ros-args --params-file params/lidar.yaml
lidar:
  ros__parameters:
    port: /dev/serial0        # read-only; the Pi's primary UART (a USB adapter: /dev/ttyUSB0)
    baud: 115200              # read-only; the sensor's factory setting
    frame_rate_hz: 0          # 0: leave the sensor's setting (100 Hz from the factory)
    save_settings: false      # true: write the settings to the sensor's flash at start-up
    frame_id: lidar_link
    variance: 0.0036          # m^2: datasheet accuracy +-6 cm taken as one sigma
    publish_invalid: true     # invalid readings as REP-117 -inf / +inf / NaN
    reconnect_period_s: 1.0
