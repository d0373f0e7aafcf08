#!/bin/bash
# Source ROS 2 and the colcon install, then run the command as this process (exec), so a
# node started by compose is PID 1 and receives `docker compose stop`'s signal itself.
set -e
# shellcheck disable=SC1090,SC1091
source "/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash"
# shellcheck disable=SC1091
source /ws/install/setup.bash
exec "$@"
