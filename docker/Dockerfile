# syntax=docker/dockerfile:1
# blimp-snn on ROS 2 Jazzy (Ubuntu 24.04), for amd64 and arm64 (the blimp's Pi Zero 2 W).
#
#   docker build -f docker/Dockerfile --target onboard -t blimp-snn:onboard .
#   docker build -f docker/Dockerfile --target workstation -t blimp-snn:workstation .
#   docker buildx build --platform linux/arm64 -f docker/Dockerfile --target onboard \
#       -t blimp-snn:onboard-arm64 --load .
#
# Two targets of one multi-stage file, not a build argument: `onboard` (controller, lidar,
# motor, recorder, sim, check: numpy + mcap, no torch) is what flies, small enough for the
# Pi's SD card; `workstation` is FROM onboard and adds the training stack (torch CPU, numba,
# evotorch, matplotlib). Targets share every onboard layer in the cache, each image is
# exactly one set of packages under its own tag, and "no torch on the blimp" is a stage
# boundary rather than a flag someone can forget (a build argument would need shell
# conditionals in RUN and give two different images the same recipe).
#
# ROS comes from apt (the base image and ros-jazzy-* packages), never from the PyPI ros-*
# wheels (x86_64 only, and a second ROS beside /opt/ros). Python-only extras go into a
# venv created with --system-site-packages, so it sees apt's numpy, yaml, serial and, via
# PYTHONPATH from setup.bash, rclpy. colcon runs under the venv's interpreter, so the
# installed scripts' shebang is /opt/venv/bin/python3 and `ros2 run` finds mcap etc. without
# PYTHONPATH tricks.
ARG ROS_DISTRO=jazzy
FROM ros:${ROS_DISTRO} AS onboard
ARG ROS_DISTRO
SHELL ["/bin/bash", "-o", "pipefail", "-c"]

RUN apt-get update && apt-get install -y --no-install-recommends \
        ros-${ROS_DISTRO}-rclpy \
        ros-${ROS_DISTRO}-std-msgs \
        ros-${ROS_DISTRO}-sensor-msgs \
        ros-${ROS_DISTRO}-geometry-msgs \
        ros-${ROS_DISTRO}-diagnostic-msgs \
        ros-${ROS_DISTRO}-rosgraph-msgs \
        ros-${ROS_DISTRO}-rmw-fastrtps-cpp \
        python3-colcon-common-extensions \
        python3-numpy \
        python3-yaml \
        python3-serial \
        python3-venv \
        python3-pip \
    && rm -rf /var/lib/apt/lists/*

# Pins: requirements/constraints.txt, the repository's own, minus the packages apt provides
# here (numpy 1.26, PyYAML, pyserial). numpy must stay apt's: the ROS message extensions are
# compiled against numpy 1.x and do not import under numpy 2, so the workstation stage pins
# numpy<2 and pandas<3 (pandas 3 requires numpy 2) instead of the .venv's versions.
ENV VIRTUAL_ENV=/opt/venv
RUN python3 -m venv --system-site-packages ${VIRTUAL_ENV}
COPY requirements/constraints.txt /tmp/constraints-repo.txt
RUN grep -v -i -E '^(numpy|pandas|pyyaml|pyserial)==' /tmp/constraints-repo.txt \
        > /tmp/constraints.txt \
    && printf 'numpy<2\npandas<3\n' >> /tmp/constraints.txt \
    && ${VIRTUAL_ENV}/bin/pip install --no-cache-dir -c /tmp/constraints.txt \
        mcap mcap-ros2-support

# The package: the files colcon needs, then a colcon build with the venv's python.
WORKDIR /ws
COPY package.xml setup.cfg setup.py pyproject.toml README.md src/blimp_snn_ros/
COPY resource src/blimp_snn_ros/resource
COPY blimp_snn_core src/blimp_snn_ros/blimp_snn_core
COPY blimp_snn_ros src/blimp_snn_ros/blimp_snn_ros
COPY params src/blimp_snn_ros/params
RUN source /opt/ros/${ROS_DISTRO}/setup.bash \
    && ${VIRTUAL_ENV}/bin/python3 /usr/bin/colcon build --base-paths src \
    && rm -rf build log \
    && head -n 1 install/blimp_snn_ros/lib/blimp_snn_ros/controller | grep -q "${VIRTUAL_ENV}"

COPY --chmod=755 docker/entrypoint.sh /entrypoint.sh
# The console scripts on PATH (`controller`, `blimp-snn` ...) beside `ros2 run blimp_snn_ros`;
# compose runs them directly so the node is PID 1 and gets compose's stop signal itself.
ENV PATH=/ws/install/blimp_snn_ros/lib/blimp_snn_ros:${VIRTUAL_ENV}/bin:${PATH} \
    ROS_DISTRO=${ROS_DISTRO} \
    FASTDDS_BUILTIN_TRANSPORTS=UDPv4 \
    PYTHONUNBUFFERED=1
# Smoke test at build time: the CLI, the onboard imports, no torch in this stage.
RUN /entrypoint.sh blimp-snn --help > /dev/null \
    && /entrypoint.sh python3 -c "import rclpy, mcap_ros2, blimp_snn_ros.nodes.controller, \
blimp_snn_ros.nodes.recorder, blimp_snn_ros.nodes.sim, blimp_snn_ros.graph.check; \
import importlib.util as u; \
assert u.find_spec('torch') is None, 'torch in the onboard image'"
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]

# ---------------------------------------------------------------------------------------------
FROM onboard AS workstation
# torch from the CPU index (an unpinned torch from PyPI pulls a multi-GB CUDA build); the
# rest pinned by the repository's constraints (minus apt's numpy, see above).
RUN ${VIRTUAL_ENV}/bin/pip install --no-cache-dir -c /tmp/constraints.txt \
        --index-url https://download.pytorch.org/whl/cpu \
        --extra-index-url https://pypi.org/simple torch \
    && ${VIRTUAL_ENV}/bin/pip install --no-cache-dir -c /tmp/constraints.txt \
        numba evotorch matplotlib
RUN /entrypoint.sh python3 -c "import torch, numba, evotorch, matplotlib, rclpy, \
sensor_msgs.msg; import numpy; assert numpy.__version__.startswith('1.'), numpy.__version__" \
    && /entrypoint.sh blimp-snn train --help > /dev/null
