# The node on a played bag: `ros2 bag play BAG --clock` in one shell,
# `ros2 launch sssmnet sssmnet_sim_time.launch.yaml` in another. use_sim_time: true makes the node's
# clock /clock (outputs are stamped with their input's stamp either way).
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
    - name: use_sim_time
      value: true
