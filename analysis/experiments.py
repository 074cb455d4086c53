"""The experiments of the paper's section 5 as the analysis reads them."""

EXPERIMENTS = {
    "r0": {"x": "r0", "label": "R0", "figures": (5, 6)},
    "effectiveness": {"x": None, "label": None, "figures": (7, 8)},
    "delay": {"x": "tau", "label": "delay τ (steps)", "figures": (9, 10)},
    "radius": {"x": "rd", "label": "rd (rc = rd / 2)", "figures": (11, 12)},
    "ratio": {"x": "rc", "label": "rc / rd (rd = 30)", "figures": (13, 14)},
    "baselines": {"x": "pursuer_policy", "label": "pursuer policy", "figures": ()},
    # the communication channel (not the paper's; analysis/channel.py)
    "loss": {"x": "packet_loss", "label": "packet loss (nothing kept)", "figures": ()},
    "loss_stale": {
        "x": "packet_loss",
        "label": "packet loss (reports kept 3 steps)",
        "figures": (),
    },
    "jitter": {"x": "tau_dist", "label": "delay model (mean 5)", "figures": ()},
    "mixed_team": {"x": "rd", "label": "the pursuers' rd (rc = rd / 2)", "figures": ()},
}
"""How the analysis reads each experiment: the x-axis field of its cells."""


def x_key(x) -> tuple:
    """Numbers in numeric order, then names (policies) in alphabetical order."""
    if isinstance(x, (int, float)) and not isinstance(x, bool):
        return (0, float(x), "")
    return (1, 0.0, str(x))
