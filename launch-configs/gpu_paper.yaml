# GPU: the paper preset (full SsSMnet) on CUDA, online learning with a larger replay buffer.
/**:
  ros__parameters:
    model:
      preset: paper
    device: cuda
    online_learning:
      enabled: true
      learning_rate: 1.0e-4
      steps_per_swap: 10
      replay_capacity: 128
      replay_capacity_mb: 2048
      batch_size: 2
      novelty_gate: true
      # On a GPU the cores' budget does not apply: the trainer steps back to back, the whole
      # network each step, on the learning core's crop.
      mode: full
      train_share: 1.0
      crop_height: 384
      crop_width: 640
    publish_depth: true
    publish_confidence: true
    checkpoint:
      interval_s: 300.0
