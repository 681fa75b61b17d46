"""Classification and TTLC metrics of the predictor's evaluation (numpy only)."""

from __future__ import annotations

from typing import Any

import numpy as np

from pdrl.predictor.dataset import CLASSES, LK


def confusion(label: np.ndarray, pred: np.ndarray, k: int = len(CLASSES)) -> np.ndarray:
    """(k, k) counts: rows true class, columns predicted."""
    return np.bincount(np.asarray(label) * k + np.asarray(pred), minlength=k * k).reshape(k, k)


def per_class(cm: np.ndarray) -> dict[str, np.ndarray]:
    """Precision, recall, F1 per class (0 where undefined)."""
    tp = np.diag(cm).astype(np.float64)
    col, row = cm.sum(axis=0), cm.sum(axis=1)
    precision = np.divide(tp, col, out=np.zeros_like(tp), where=col > 0)
    recall = np.divide(tp, row, out=np.zeros_like(tp), where=row > 0)
    s = precision + recall
    f1 = np.divide(2 * precision * recall, s, out=np.zeros_like(tp), where=s > 0)
    return {"precision": precision, "recall": recall, "f1": f1, "support": row}


def auc_binary(score: np.ndarray, positive: np.ndarray) -> float:
    """Area under the ROC curve by the rank-sum (Mann-Whitney) formula, ties averaged; NaN if one
    class is absent."""
    score = np.asarray(score, dtype=np.float64)
    positive = np.asarray(positive, dtype=bool)
    n_pos, n_neg = int(positive.sum()), int((~positive).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    order = np.argsort(score, kind="mergesort")
    s = score[order]
    ranks = np.empty(s.size, dtype=np.float64)
    # average ranks over ties
    start = np.flatnonzero(np.r_[True, s[1:] != s[:-1]])
    end = np.r_[start[1:], s.size]
    avg = 0.5 * (start + end - 1) + 1.0
    ranks[order] = np.repeat(avg, end - start)
    return float((ranks[positive].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))


def auc_macro(prob: np.ndarray, label: np.ndarray) -> float:
    """One-vs-rest AUC averaged over the classes present."""
    vals = [auc_binary(prob[:, c], label == c) for c in range(prob.shape[1])]
    vals = [v for v in vals if np.isfinite(v)]
    return float(np.mean(vals)) if vals else float("nan")


def ttlc_rmse(pred: np.ndarray, ttlc: np.ndarray, label: np.ndarray) -> float:
    """RMSE (s) of the TTLC over lane-change samples."""
    lc = np.asarray(label) != LK
    if not lc.any():
        return float("nan")
    return float(np.sqrt(np.mean((np.asarray(pred)[lc] - np.asarray(ttlc)[lc]) ** 2)))


def early_recognition(event: np.ndarray, ttlc: np.ndarray, correct: np.ndarray) -> tuple[float, float, int]:
    """How early lane changes are recognised.

    ``event``: an id per lane-change sample (the same for the samples leading to one lane change),
    ``ttlc`` their time before it, ``correct`` whether the predicted class was right. For each
    event, the time before the lane change from which the prediction is right at every later
    sample (0 when it is wrong at the last one). Returns (mean s, share of events recognised at
    all, number of events)."""
    event = np.asarray(event)
    if event.size == 0:
        return float("nan"), float("nan"), 0
    ttlc = np.asarray(ttlc, dtype=np.float64)
    correct = np.asarray(correct, dtype=bool)
    order = np.lexsort((ttlc, event))  # per event, nearest the lane change first
    e, t, c = event[order], ttlc[order], correct[order]
    first = np.r_[True, e[1:] != e[:-1]]
    group = np.cumsum(first) - 1
    n = int(group[-1]) + 1
    # within an event walking away from the lane change, the run of correct samples from the start
    wrong = (~c).astype(np.int64)
    csum = np.cumsum(wrong)
    base = np.repeat(csum[first] - wrong[first], np.diff(np.r_[np.flatnonzero(first), e.size]))
    wrong_seen = csum - base  # wrong samples up to and including this one within the event
    ok = wrong_seen == 0
    earliest = np.zeros(n)
    np.maximum.at(earliest, group[ok], t[ok])
    recognised = np.zeros(n, dtype=bool)
    recognised[group[ok]] = True
    return float(earliest.mean()), float(recognised.mean()), n


def summary(
    prob: np.ndarray, ttlc_pred: np.ndarray, label: np.ndarray, ttlc: np.ndarray, event: np.ndarray
) -> dict[str, Any]:
    """All figures of one method on one split."""
    pred = prob.argmax(axis=1)
    cm = confusion(label, pred)
    pc = per_class(cm)
    lc = label != LK
    early, share, n_events = early_recognition(event[lc], ttlc[lc], (pred == label)[lc])
    out: dict[str, Any] = {
        "samples": int(label.size),
        "accuracy": float((pred == label).mean()) if label.size else float("nan"),
        "f1_macro": float(pc["f1"].mean()),
        "auc": auc_macro(prob, label),
        "ttlc_rmse": ttlc_rmse(ttlc_pred, ttlc, label),
        "early_s": early,
        "recognised": share,
        "events": n_events,
    }
    for i, name in enumerate(CLASSES):
        out[f"precision_{name}"] = float(pc["precision"][i])
        out[f"recall_{name}"] = float(pc["recall"][i])
        out[f"f1_{name}"] = float(pc["f1"][i])
    out["confusion"] = cm
    return out
