"""Where a TinyTaxiNet is wrong: its errors region by region of the verification box, by time of day.

The regions are those the paper's findings are about: the centre of the runway at small headings
(where TaxiNet's runs were dense), and the edges (|px| >= 7 m) at large headings (|theta| >= 10 deg),
heading out towards the nearer edge (finding 1: little runway in view; no training run goes there) or
back in towards the centre.
"""

from __future__ import annotations

import numpy as np

REGIONS = {
    "box": "uniform over the verification box",
    "centre": "|px| <= 4 m, |theta| <= 10 deg",
    "edge, heading out": "|px| >= 7 m, |theta| >= 10 deg, nose towards the nearer edge",
    "edge, heading in": "|px| >= 7 m, |theta| >= 10 deg, nose towards the centreline",
}


def region_masks(states: np.ndarray) -> dict[str, np.ndarray]:
    px, theta = states[:, 0], states[:, 2]
    edge = (np.abs(px) >= 7.0) & (np.abs(theta) >= 10.0)
    return {
        "box": np.ones(len(states), bool),
        "centre": (np.abs(px) <= 4.0) & (np.abs(theta) <= 10.0),
        "edge, heading out": edge & (px * theta > 0),
        "edge, heading in": edge & (px * theta < 0),
    }


def errors(pred: np.ndarray, labels: np.ndarray) -> dict[str, float]:
    """RMSE and mean error (bias) of cte (m) and he (deg), and the sample count."""
    err = pred - labels
    rmse = np.sqrt((err**2).mean(0))
    bias = err.mean(0)
    return {"n": int(len(err)), "cte_rmse": round(float(rmse[0]), 3), "he_rmse": round(float(rmse[1]), 3),
            "cte_bias": round(float(bias[0]), 3), "he_bias": round(float(bias[1]), 3)}


def by_time_and_region(pred: np.ndarray, labels: np.ndarray, states: np.ndarray, times: np.ndarray) -> dict:
    """{time_of_day: {region: errors}} over the regions that hold samples."""
    out = {}
    for tod in sorted(set(times.tolist())):
        at = times == tod
        masks = region_masks(states[at])
        out[f"{tod:g}"] = {name: errors(pred[at][m], labels[at][m]) for name, m in masks.items() if m.any()}
    return out


def table(results: dict) -> str:
    """The errors as a plain-text table, one row per time of day and region."""
    lines = [f"{'time':>6}  {'region':<18} {'n':>5}  {'cte RMSE':>8}  {'cte bias':>8}  {'he RMSE':>7}  {'he bias':>7}"]
    for tod, regions in results.items():
        for name, e in regions.items():
            lines.append(f"{tod:>6}  {name:<18} {e['n']:>5}  {e['cte_rmse']:>6.2f} m  {e['cte_bias']:>+6.2f} m"
                         f"  {e['he_rmse']:>5.1f} d  {e['he_bias']:>+5.1f} d")
    return "\n".join(lines)
