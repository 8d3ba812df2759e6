"""The paper's figures the demo's claims are held against, in one place, each cited by table, figure or section.

The paper: "Robust and Context-Aware Real-Time Collaborative Robot Handling via Dynamic Gesture Commands"
(the CCHP paper, shared/paper/cchp-paper.tex; figures cited by their LaTeX labels, whose numbers the
typesetting decides). Table I cells are (translational RMSE cm/s, mean
rotational error deg/s) over all target time steps; None where the paper prints NA.
"""

from __future__ import annotations

import math

#: Table I (table:loss, "Test losses of different models", sec. V-B, read in V-C): {row: {setting: (cm/s, deg/s) or None}}
TABLE_I: dict[str, dict[str, tuple[float, float] | None]] = {
    "mc": {"matching": (4.5, 8.814), "mis_motion": None, "new_user": (4.4, 8.499), "noisy": (5.9, 12.626)},
    "lstm": {"matching": (3.9, 10.851), "mis_motion": None, "new_user": (4.5, 12.328), "noisy": (5.1, 12.411)},
    "ranp": {"matching": (4.1, 6.190), "mis_motion": (4.3, 6.851), "new_user": (4.6, 7.307), "noisy": (6.1, 13.603)},
    "cchp": {"matching": (3.7, 5.776), "mis_motion": (4.0, 6.322), "new_user": (4.1, 6.830), "noisy": (4.4, 8.585)},
}

#: the user study's effort means (fig:effort in fig:traj_effort: CCHP, MC) and its paired t-tests over 10
#: users (sec. VI-C):
#: {metric: (name, unit, CCHP mean, MC mean, t(9), p)}
EFFORT = {"hand_translation_m": ("distance", "m", 0.652, 1.808, -8.59, 0.003),
          "hand_rotation_deg": ("rotation", "deg", 378.2, 810.4, -6.85, 0.006),
          "time_s": ("time", "s", 32.0, 63.9, -7.84, 0.004)}

#: sec. V-C, fig:cumulative_error: "the top 10 % cumulative rotation errors within 5-second interactions concentrate at
#: 10 degrees with CCHP and at 40 degrees with motion cloning" (deg)
TOP_CUMULATIVE_ROTATION_DEG = {"cchp": 10.0, "mc": 40.0}

#: Table II (tab:user_study, sec. VI-C, 7-point Likert scales, Wilcoxon signed-rank): {scale: (MC LSM, CCHP LSM, W, p)}
SUBJECTIVE = {"understanding": (3.83, 5.77, 2, 0.006), "collaboration": (4.53, 6.00, 3, 0.010)}

#: what the paper says, quoted (sec. V-C and VI-C), by the claim it backs
QUOTES = {
    "context": "the loss is consistently lower when the target motions appear in context",
    "new_user": "The CCHP model achieves the best accuracy for new user data",
    "noisy": "With input noises, we notice worse performance across all models, but our CCHP variants show "
             "the most robustness",
    "cumulative": "the top 10% cumulative rotation errors within 5-second interactions concentrate at 10 "
                  "degrees with CCHP and at 40 degrees with motion cloning",
    "effort": "The use of context reduces human effort in translation, rotation and time",
    "subjective": "with context (CCHP), the robot understands user input better and leads to better collaboration",
    "ablations": "all p_TF values except 0.9 lead to similar scores to our main model; the model is not "
                 "sensitive to p_M values",
}


def noise_added(row: str) -> tuple[float, float] | None:
    """The error the Noisy column adds to Matching in Table I, sqrt(Noisy^2 - Matching^2) per metric (cm/s,
    deg/s), the robustness figure of issue 32's decision 1; None where the paper has no cell."""
    m, n = TABLE_I[row]["matching"], TABLE_I[row]["noisy"]
    if m is None or n is None:
        return None
    t, r = (math.copysign(math.sqrt(abs(b * b - a * a)), b * b - a * a) for a, b in zip(m, n))
    return t, r
