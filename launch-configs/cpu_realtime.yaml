# CPU, real time: the realtime preset, online learning on with a small replay buffer and fewer steps
# between weight swaps; approximate sync for cameras that are not hardware-triggered.
/**:
  ros__parameters:
    model:
      preset: realtime
    device: cpu
    online_learning:
      enabled: true
      steps_per_swap: 5
      replay_capacity: 16
      replay_capacity_mb: 128
      batch_size: 1
      novelty_gate: true
    approximate_sync: true
    approximate_sync_tolerance_seconds: 0.005
    queue_size: 5
    publish_depth: true
    publish_confidence: false
