# casescan on the official ROS 2 Jazzy image: rosdep install, colcon build, sourced entrypoint.
#   docker build -f docker/Dockerfile -t casescan .      (from the repository root)
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST \
    PYTHONUNBUFFERED=1

# Packages rosdep cannot resolve from the package.xml files (not in rosdistro for noble).
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-colcon-common-extensions \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY ros2_ws/src src
COPY requirements/requirements.in /tmp/requirements.in

# System dependencies of every package.xml; rosbags, trimesh, pybullet and embreex come
# from PyPI (not apt packages on noble; the *-pip keys are installed here directly).
RUN apt-get update && rosdep update --rosdistro jazzy \
    && rosdep install --from-paths src --ignore-src -y --rosdistro jazzy \
        --skip-keys "python3-rosbags python3-trimesh-pip python3-pybullet-pip python3-embreex" \
    && pip3 install --break-system-packages --no-cache-dir rosbags pybullet embreex trimesh \
    && rm -rf /var/lib/apt/lists/*

RUN source /opt/ros/jazzy/setup.bash && colcon build --merge-install \
        --cmake-args -DBUILD_TESTING=OFF

COPY docker/entrypoint.sh /entrypoint.sh
RUN chmod +x /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "run", "casescan_bringup", "session", "--out", "/data/session"]
