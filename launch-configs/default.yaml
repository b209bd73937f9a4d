# sssmnet node parameters at their defaults (ROS 2 --params-file layout). Generated from the
# declarations (node/src/params/declarations.rs): sssmnet node --dump-params > launch-configs/default.yaml
#   ros2 run ... sssmnet --ros-args --params-file launch-configs/default.yaml
# Read-only parameters (RO) are taken at start-up only; the others can be changed with
# `ros2 param set /stereo/sssmnet <name> <value>`.
/**:
  ros__parameters:
    model:
      # Network preset.
      preset: "realtime"  # RO; realtime | fast | paper
      # Path of the initial weights; empty = the weights shipped with the package.
      weights: ""  # RO
      # Maximum disparity of the cost volume in pixels; 0 = the preset's value.
      max_disparity: 0  # RO; [0, 1024]
      # Run the full-resolution refinement at inference (more accurate, slower); false = the cost volume's estimate upsampled.
      refinement: true  # RO
      # Guide each frame's inference by the semi-global matcher's confident disparities (Guided Stereo Matching): more accurate before adaptation, and the matcher's time added to each frame.
      guided: false  # RO
      # Coarse-to-fine stages run at inference (realtime has 3: 1/8, 1/4, 1/2); fewer is faster, and local matching does the finest stage's sub-pixel work; 0 = all.
      inference_stages: 1  # RO; [0, 16]
      # Refine each frame's disparity by census matching within a few pixels of the network's estimate (sub-pixel, where unambiguous): more accurate, and its time (BENCHMARKS.md) added to each frame's.
      local_match: true  # RO
      # Give the pixels of each estimate that lose their right-view pixel to another pixel of the row matching it better (by census cost; the uniqueness constraint: an occlusion, or a foreground bled over one), the smaller disparity beside their run, the background's; and the columns the frame's edge hides from the right camera (a match outside the right image, or the row's first pixels where fewer than the losing run after them) the median of the pixels seen after them; all at confidence 0 (so that confidence_threshold > 0 leaves them invalid).
      visibility_fill: true  # RO
    # Compute device; auto = CUDA if available, else CPU.
    device: "auto"  # RO; auto | cpu | cuda
    online_learning:
      # Keep adapting the network to the incoming images (self-supervised); false = inference only.
      enabled: true
      # Optimiser learning rate for online adaptation.
      learning_rate: 0.001  # [0.0, 0.01]
      # Training steps between publishing updated weights to the inference model.
      steps_per_swap: 2  # [1, 10000]
      # Replay buffer size in frames.
      replay_capacity: 32  # [1, 10000]
      # Replay buffer memory bound in MiB (whichever of frames / MiB is reached first).
      replay_capacity_mb: 512  # [1, 1048576]
      # Weight omega_s of the edge-aware disparity smoothness loss on the live stream.
      smoothness_weight: 0.001  # [0.0, 1.0]
      # Weight of the hypothesis-level matching term added to the paper's loss (0 = the paper's loss alone); it keeps adaptation from collapsing on weakly textured scenes.
      hypothesis_weight: 1.0  # [0.0, 10.0]
      # Weight of the proxy term: L1 distance to the confident disparities of the built-in semi-global matcher, computed once per frame admitted to the replay buffer (0 = the photometric loss alone).
      proxy_weight: 0.1  # [0.0, 10.0]
      # The matcher's labels are filled along each row between two labels within this many pixels of each other, by their linear interpolation: textureless walls and planes, which no matcher labels and adaptation otherwise moves at will, get the surface around them (0 = the matcher's labels alone).
      label_fill: 1.0  # [0.0, 16.0]
      # Labels whose match lies within this many pixels of the other view's edge are dropped, after the fills: there the network's cost volume is cut short, so it cannot fit them, and fitting them dragged the columns the frame's edge hides (0 = keep them).
      label_edge_margin: 25.0  # [0.0, 256.0]
      # Flat, uniformly coloured image segments (a textureless wall) whose labels lie, for at least this share of them, within 1 px of one constant disparity or plane get that surface at their unlabelled pixels near a label that agrees with it, in both views; the held-back frames the drift guard judges on keep the matcher's and the row fill's labels alone (0 = no segment fill).
      label_segments: 0.7  # [0.0, 1.0]
      # Weight of the anchor term: L1 distance to the initial weights' own disparities at the pixels the matcher leaves unlabelled (occlusions, no texture), where adaptation has nothing to go by and otherwise drifts (0 = those pixels free).
      anchor_weight: 0.003  # [0.0, 10.0]
      # Weight of the paper's maximum-depth heuristic (mean disparity in pixels) during online learning; 0 by default: it drags regions that are ambiguous along the epipolar line to zero disparity.
      max_depth_weight: 0.0  # [0.0, 0.01]
      # Frames per training step, drawn from the replay buffer.
      batch_size: 1  # [1, 16]
      # Height of the random training crop in pixels (frames smaller than the crop are used whole).
      crop_height: 384  # [16, 4096]
      # Width of the random training crop in pixels (frames smaller than the crop are used whole).
      crop_width: 512  # [16, 4096]
      # full = each step trains the whole network; modular = each step trains one block (features, regularizer, stages or refinement) on the loss of its own output with the others frozen, the block drawn by a reward from the loss trend (MADNet's modular adaptation): cheaper steps.
      mode: "full"  # full | modular
      # The steps leave the feature extractor as it is and train the cost volume's regularizer and the stages after it (in modular mode the features' block is never drawn): cheaper steps; adapted on one pair at a time, the pixels the matcher leaves unlabelled lost less, but on the stream benchmark it did a little worse than training the features.
      freeze_features: false
      # Share of wall time the trainer may compute (frame admission and steps); it rests in between so that inference keeps the rest of the cores' time. 1 = no limit.
      train_share: 1.0  # [0.01, 1.0]
      # Inference first: while it falls behind its input (pairs superseded), the trainer cuts its share of wall time at each step, down to a part of train_share that keeps it learning, and takes it back as inference keeps up (train_share_effective, trainer_yields).
      inference_priority: false
      # Training steps between two frames the trainer takes from inference (the newest one; taking a frame costs about a step: the novelty gate's forward pass and the matcher's labels); at every step while the replay buffer holds fewer than 2 frames (a new scene), whose frames skip the gate.
      steps_per_frame: 4  # [1, 1000]
      # Intra-op threads of the trainer (LibTorch's OpenMP team is per calling thread) and of its matcher.
      train_threads: 1  # [1, 256]
      # Scheduling niceness of the trainer thread (Linux, per thread): 19 = it computes only on the time inference and the node's other threads leave; 0 = as they do (fair shares of the cores).
      train_niceness: 19  # RO; [0, 19]
      # Store a frame in the replay buffer only if its loss is unusual versus the running statistics.
      novelty_gate: true
      # Restore the last good weights when the loss exceeds this multiple of its running mean.
      rollback_factor: 3.0  # [1.0, 100.0]
      # Seed of the online learner's random draws (which replay frames a step takes, where it crops them, which block a modular step trains); a new value restarts the draws from it. Replays with the same seed repeat each other; other seeds measure the run-to-run spread.
      seed: 0  # [0, 9223372036854775807]
      # Admitted frames held back from training (one in four) to validate the weights before they are published: weights that do worse on them than the published or the initial weights are discarded (the drift guard); 0 = publish without validation.
      validation_frames: 3  # [0, 64]
      # The drift guard discards weights whose mean error on the held-back frames exceeds (1 + this) x that of the published weights or of the initial ones.
      validation_tolerance: 0.02  # [0.0, 10.0]
      # The drift guard publishes weights only when their mean error on the held-back frames is below (1 - this) x the best published weights'; between that and the tolerance they go on training unpublished (trainer_validation_withheld); 0 = publish whatever the tolerance admits.
      validation_margin: 0.0  # [0.0, 0.5]
      # Decay of the moving average of the trained weights that the drift guard judges and inference gets: each step moves the average by (1 - this) toward the weights just trained, so that what one crop pulled one way and the next another cancels out; 0 = the trained weights themselves.
      weight_average: 0.8  # [0.0, 0.99]
      # Ceiling of the average's decay as a scene's steps accumulate: at a scene's n-th step (over all its visits) the decay is n / (n + 1), the running mean of its weights since its start, kept between online_learning.weight_average and this, so that a scene trained long moves its published weights less per step; at or below online_learning.weight_average, that decay throughout.
      weight_average_max: 0.9  # [0.0, 0.99]
      # Ceiling of the average's decay on a scene brought back from the scene memory (a revisit, or a scene of a restored checkpoint): its published weights hold what it learnt before, and each step of a revisit moves them by (1 - this) toward the weights just trained, so that the steps' noise does not undo it; at or below online_learning.weight_average_max, that ceiling.
      weight_average_revisit_max: 0.97  # [0.0, 0.99]
      # Steps over which the learning rate ramps up to online_learning.learning_rate after the optimiser starts (a new scene, a rollback): Adam's first updates move every weight by about the learning rate, whatever its gradient.
      warmup_steps: 3  # [1, 1000]
      # Share of the training crops drawn from the newest frame in the replay buffer, the rest uniformly from all of it: more follows the current scene faster, less remembers more.
      recent_share: 0.0  # [0.0, 1.0]
      # Scenes whose adapted weights are kept: a frame whose colour histograms are farther than online_learning.scene_threshold from the scene in view switches to the nearest remembered scene's weights, or starts a new scene from the initial weights (the least recently seen one forgotten when full); 0 = one set of weights adapted across all scenes.
      scene_memory: 32  # [0, 256]
      # Hellinger distance between the colour histograms of the left view beyond which a frame shows another scene (0 = identical, 1 = nothing in common).
      scene_threshold: 0.18  # [0.0, 1.0]
      # MiB of replay frames kept for the remembered scenes not in view: a scene left keeps its replay buffer with its weights, and a revisit trains on those frames from its first step instead of on its first few new ones alone; beyond this, the scene keeping the most frames forgets its oldest first (0 = a scene's frames are forgotten when it is left); scene_replay_frames, scene_replay_mib and scene_replay_forgotten in /diagnostics say what is kept and what was forgotten.
      scene_replay_mb: 512  # [0, 1048576]
    # Intra-op threads of inference; 0 = one per core.
    inference_threads: 1  # [0, 256]
    # Smallest disparity searched, in pixels (stereo_image_proc's min_disparity): the network searches min_disparity to min_disparity plus the cost volume's range, by moving the right view that many columns before inference and training; negative for rigs whose far points have negative disparity (converging cameras, a principal-point offset), positive to spend the range on near points. DisparityImage's min_disparity and max_disparity give the range searched.
    min_disparity: 0  # RO; [-2048, 2048]
    # Pair left/right images whose stamps differ (see approximate_sync_tolerance_seconds); false = equal stamps only.
    approximate_sync: false  # RO
    # With approximate_sync: maximum stamp difference; 0 = pair nearest stamps (like ApproximateTime).
    approximate_sync_tolerance_seconds: 0.0  # RO; [0.0, 10.0]
    # Per-input synchronizer queue length.
    queue_size: 5  # RO; [1, 1000]
    # Image transport of the input images, as image_transport names it: raw = sensor_msgs/Image on the image topics; compressed = sensor_msgs/CompressedImage (JPEG or PNG) on `<image topic>/compressed`.
    image_transport: "raw"  # RO; raw | compressed
    # Publish a REP-118 depth image (32FC1, metres) on `depth`.
    publish_depth: true
    # Publish a per-pixel confidence image (32FC1, [0,1]) on `confidence`.
    publish_confidence: false
    # Publish an organised XYZRGB point cloud (sensor_msgs/PointCloud2, metres, left optical frame, colour from the left image; points without depth are NaN) on `points2`, as stereo_image_proc's point_cloud_node.
    publish_point_cloud: false
    point_cloud:
      # Points farther than this many metres (along z) are NaN in `points2`; 0 = no limit.
      max_range: 0.0  # [0.0, 10000.0]
    # Set disparity to invalid where confidence is below this; 0 = dense output.
    confidence_threshold: 0.0  # [0.0, 1.0]
    checkpoint:
      # Directory for checkpoints of the adapted weights (every remembered scene's, with scene memory), the newest resumed at start; empty disables checkpointing.
      dir: ""
      # Seconds between checkpoints; 0 = only at shutdown.
      interval_s: 300.0  # [0.0, 86400.0]
    # Use /clock as the node clock (bag replay with --clock).
    use_sim_time: false
    qos:
      subscription:
        # Reliability of the image and camera_info subscriptions (SensorDataQoS default).
        reliability: "best_effort"  # RO; best_effort | reliable
        # History depth of the subscriptions.
        depth: 5  # RO; [1, 1000]
      publisher:
        # Reliability of the output publishers.
        reliability: "reliable"  # RO; best_effort | reliable
        # History depth of the output publishers.
        depth: 1  # RO; [1, 1000]
        # Durability of the output publishers.
        durability: "volatile"  # RO; volatile | transient_local
