# The live node: `ros2 launch sssmnet sssmnet.launch.yaml` (after `colcon build`, `source install/setup.bash`).
# Subscribes <namespace>/left/image_rect, right/image_rect, left/camera_info, right/camera_info;
# publishes <namespace>/disparity, depth, (confidence, points2 when enabled). Parameters: params_file,
# e.g. `params_file:=$(ros2 pkg prefix sssmnet)/share/sssmnet/launch-configs/cpu_realtime.yaml`.
launch:
- arg:
    name: namespace
    default: stereo
- arg:
    name: params_file
    default: $(find-pkg-share sssmnet)/launch-configs/default.yaml
- node:
    pkg: sssmnet
    exec: sssmnet
    name: sssmnet
    namespace: $(var namespace)
    args: node
    output: screen
    param:
    - from: $(var params_file)
