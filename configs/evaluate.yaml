# Evaluation (pipeline/stages/evaluate.py, pipeline/evaluation.py).
max_false_alarm_rate: 0.02     # low-adhesion detection at <= 2 % false alarms per window (issue 5)
sustained_windows: 3           # a step is detected at the first of this many consecutive low-adhesion windows
# model folders under --models: <family> for the paper_full set, <family>-<set> for the others (dvc.yaml train)
models: [threshold, gradient_boosting, cnn, gradient_boosting-bogie_acc]
