# The fast preset without its refinement: the network of pretraining stage 1 (scripts/pretrain.sh).
preset: fast
feature: {conv_layers: 9, channels: 16, downsample: 8}
volume: {mode: concat_corr, max_disparity: 128}
regularizer: {channels: 8, down_levels: 2}
refinement: {channels: 0, dilations: [], downsample: 1}
