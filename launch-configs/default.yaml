# sssmnet node parameters at their defaults (ROS 2 --params-file layout).
#   ros2 run ... sssmnet --ros-args --params-file launch-configs/default.yaml
# Read-only parameters (marked RO) are taken at start-up only; the others can be changed with
# `ros2 param set /stereo/sssmnet <name> <value>`.
/**:
  ros__parameters:
    model:
      preset: fast            # RO: fast | paper
      weights: ""             # RO: empty = shipped weights
      max_disparity: 0        # RO: 0 = preset's value
      refinement: true        # RO: false = skip the full-resolution refinement (faster, coarser)
    device: auto              # RO: auto | cpu | cuda
    online_learning:
      enabled: true
      learning_rate: 1.0e-4   # [0, 1e-2]
      steps_per_swap: 10      # [1, 10000]
      replay_capacity: 32     # frames, [1, 10000]
      replay_capacity_mb: 512
      smoothness_weight: 0.001  # [0, 1]
      hypothesis_weight: 1.0  # [0, 10], 0 = the paper's loss alone
      max_depth_weight: 0.0   # [0, 0.01], the paper's omega_m (0.001 in pretraining)
      batch_size: 1           # [1, 16]
      novelty_gate: true
      rollback_factor: 3.0    # [1, 100] x running-mean loss
    approximate_sync: false   # RO
    approximate_sync_tolerance_seconds: 0.0  # RO
    queue_size: 5             # RO
    image_transport: raw      # RO
    publish_depth: true
    publish_confidence: false
    confidence_threshold: 0.0  # [0, 1], 0 = dense
    checkpoint:
      dir: ""                 # empty = no checkpoints
      interval_s: 300.0       # [0, 86400], 0 = only at shutdown
    use_sim_time: false
    qos:
      subscription:
        reliability: best_effort  # RO: best_effort | reliable
        depth: 5                  # RO
      publisher:
        reliability: reliable     # RO
        depth: 1                  # RO
        durability: volatile      # RO: volatile | transient_local
