"""The short DVC metrics (metrics/summary/<model>.json) drawn from the detailed evaluate.json."""

from pipeline.evaluation import summary_metrics


def _split(f1, det=None, fa=None):
    return {"macro_f1": f1, "accuracy": 0.5, "low_adhesion_detection_rate": det, "low_adhesion_false_alarm_rate": fa,
            "confusion_matrix": [[1, 0], [0, 1]], "recall": {"dry": 1.0}}


def test_summary_picks_worst_and_main_splits():
    detail = {"cnn": {"repeat_track": _split(0.97), "unseen_track": _split(0.95, det=0.98, fa=0.02),
                      "unseen_track@200kmh": _split(0.90), "misaligned_1s": _split(0.96),
                      "step_detection_delay_s": 2.5, "step_detection_delay_m": 40.0},
              "threshold": {"repeat_track": _split(0.40), "step_detection_delay_s": None}}
    s = summary_metrics(detail)
    assert s["cnn"] == {"macro_f1_worst": 0.9, "worst_split": "unseen_track@200kmh",
                        "macro_f1": {"repeat_track": 0.97, "unseen_track": 0.95, "misaligned_1s": 0.96},
                        "detection_rate": 0.98, "false_alarm_rate": 0.02, "step_delay_s": 2.5}
    # Splits a model lacks are left out, not invented; a single split is its own worst.
    assert s["threshold"]["macro_f1"] == {"repeat_track": 0.4} and s["threshold"]["worst_split"] == "repeat_track"
    assert s["threshold"]["detection_rate"] is None and s["threshold"]["step_delay_s"] is None
    # Short: a handful of leaves per model, against the detail's dozens.
    leaves = len(s["cnn"]) - 1 + len(s["cnn"]["macro_f1"])
    assert leaves <= 8
