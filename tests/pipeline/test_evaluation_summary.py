"""The short DVC metrics (metrics/summary/<model>.json) drawn from the detailed evaluate.json."""

from pipeline.evaluation import summary_metrics


def _split(f1, det=None, fa=None):
    return {"macro_f1": f1, "accuracy": 0.5, "low_adhesion_detection_rate": det, "low_adhesion_false_alarm_rate": fa,
            "confusion_matrix": [[1, 0], [0, 1]], "recall": {"dry": 1.0}}


def test_summary_picks_worst_and_main_splits():
    detail = {"cnn": {"repeat_track": _split(0.97, det=0.99, fa=0.01), "unseen_track": _split(0.95, det=0.98, fa=0.03),
                      "unseen_track@200kmh": _split(0.90, det=0.5, fa=0.2), "misaligned_1s": _split(0.96),
                      "unseen_family:damper_model=viscous": _split(0.93, det=0.97, fa=0.04),
                      "unseen_family_worst": {"split": "unseen_family:damper_model=viscous", "metric": "macro_f1",
                                              "value": 0.93},
                      "decision_threshold": {"threshold": 0.41, "chosen_on": "validation"},
                      "selection": {"rank": 1}, "step_detection_delay_s": 2.5, "step_detection_delay_m": 40.0},
              "threshold": {"repeat_track": _split(0.40), "step_detection_delay_s": None}}
    s = summary_metrics(detail)
    # the worst over every split and breakdown; detection and false alarms at the fixed threshold, worst of the
    # splits (breakdowns, here the 0.5 / 0.2 of @200kmh, left out)
    assert s["cnn"] == {"macro_f1_worst": 0.9, "worst_split": "unseen_track@200kmh",
                        "macro_f1": {"repeat_track": 0.97, "unseen_track": 0.95, "unseen_family": 0.93},
                        "detection_rate_worst": 0.97, "false_alarm_rate_worst": 0.04, "threshold": 0.41,
                        "step_delay_s": 2.5, "rank": 1}
    # Splits a model lacks are left out, not invented; a single split is its own worst.
    assert s["threshold"]["macro_f1"] == {"repeat_track": 0.4} and s["threshold"]["worst_split"] == "repeat_track"
    assert s["threshold"]["detection_rate_worst"] is None and s["threshold"]["step_delay_s"] is None
    # Short: about ten leaves per model, against the detail's hundreds.
    leaves = len(s["cnn"]) - 1 + len(s["cnn"]["macro_f1"])
    assert leaves <= 12
