# Leak-free evaluation splits (issue 5), by track section and pass (configs/simulate.yaml makes them).
# train: the training passes over the training sections.
# repeat_track: later passes over the same sections (new sensor noise, speed within +-5 %, degraded track).
# unseen_track: sections never seen in training (their own dry reference pass is used as reference).
# misaligned_<d>s: repeat passes featurised again with the reference delayed by d seconds.
train_sections: [S01, S02, S03]
train_passes: [0, 1]
repeat_passes: [2]
unseen_sections: [S04, S05]
