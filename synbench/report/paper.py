"""The paper's published numbers (docs/science.md §6; Farsang et al., Tables I-V), for the side-by-side columns.

These are shown beside synbench's measurements and never flow into a measured column. Keys are
network ids ``<model>-<wiring><size>`` (the run name without the seed). Seasons: "summer",
"winter"; noise levels as the paper labels them (0, 0.1, 0.2 — the paper's "variance").
"""
from __future__ import annotations

#: the paper's five networks in its table order: id -> (model, wiring, size); display names: synbench.networks.label
NETWORKS: dict[str, tuple[str, str, int]] = {
    "ltc-ncp19": ("ltc", "ncp", 19),
    "ltc-fully19": ("ltc", "fully", 19),
    "ctrnn-ncp19": ("ctrnn", "ncp", 19),
    "ctrnn-ncp64": ("ctrnn", "ncp", 64),
    "ctrnn-fully64": ("ctrnn", "fully", 64),
}

#: Table I: neurons, synapses, trainable parameters of the cell (input/output maps excluded)
TABLE1 = {
    "ltc-ncp19": {"neurons": 19, "synapses": 444, "params": 1833},
    "ltc-fully19": {"neurons": 19, "synapses": 1577, "params": 6365},
    "ctrnn-ncp19": {"neurons": 19, "synapses": 444, "params": 482},
    "ctrnn-ncp64": {"neurons": 64, "synapses": 1700, "params": 1828},
    "ctrnn-fully64": {"neurons": 64, "synapses": 8192, "params": 8320},
}

#: Table II: validation MSE and weighted MSE (scaled labels), mean and std over 5 trained models
TABLE2 = {
    "ltc-ncp19": {"mse": (0.173, 0.021), "wmse": (0.011, 0.001)},
    "ltc-fully19": {"mse": (0.200, 0.027), "wmse": (0.010, 0.001)},
    "ctrnn-ncp19": {"mse": (0.174, 0.012), "wmse": (0.015, 0.002)},
    "ctrnn-ncp64": {"mse": (0.163, 0.017), "wmse": (0.012, 0.002)},
    "ctrnn-fully64": {"mse": (0.219, 0.015), "wmse": (0.018, 0.002)},
}

#: Table III: crash likelihood over 125 episodes per (season, noise)
_T3_ORDER = [("summer", 0.0), ("winter", 0.0), ("summer", 0.1), ("winter", 0.1), ("summer", 0.2), ("winter", 0.2)]
_T3 = {
    "ltc-ncp19": [0, 0, 0, 0, 0.11, 0.01],
    "ltc-fully19": [0, 0, 0, 0, 0.18, 0.02],
    "ctrnn-ncp19": [0, 0, 0, 0, 0.20, 0.08],
    "ctrnn-ncp64": [0, 0, 0, 0, 0.05, 0.03],
    "ctrnn-fully64": [0, 0.02, 0.09, 0.06, 0.68, 0.25],
}
TABLE3 = {net: dict(zip(_T3_ORDER, map(float, v))) for net, v in _T3.items()}
EPISODES_PER_CONDITION = 125

#: Table IV: Lipschitz constant (mean, std over episodes) at noise 0 and 0.1, and trajectory
#: similarity clean vs noise 0.1, per season
_L = {  # summer0, winter0, summer0.1, winter0.1 as (mean, std)
    "ltc-ncp19": [(0.0081, 0.0028), (0.0087, 0.0031), (0.0115, 0.0028), (0.0113, 0.0036)],
    "ltc-fully19": [(0.0076, 0.0022), (0.0101, 0.0045), (0.0124, 0.0028), (0.0126, 0.0041)],
    "ctrnn-ncp19": [(0.0107, 0.0097), (0.0150, 0.0098), (0.0143, 0.0093), (0.0172, 0.0092)],
    "ctrnn-ncp64": [(0.0109, 0.0067), (0.0124, 0.0070), (0.0124, 0.0060), (0.0148, 0.0070)],
    "ctrnn-fully64": [(0.0076, 0.0029), (0.0107, 0.0089), (0.0126, 0.0033), (0.0122, 0.0049)],
}
_S = {  # similarity summer, winter at noise 0.1
    "ltc-ncp19": [(0.971, 0.043), (0.980, 0.027)],
    "ltc-fully19": [(0.967, 0.046), (0.976, 0.030)],
    "ctrnn-ncp19": [(0.964, 0.054), (0.968, 0.047)],
    "ctrnn-ncp64": [(0.962, 0.057), (0.967, 0.047)],
    "ctrnn-fully64": [(0.911, 0.171), (0.970, 0.040)],
}
TABLE4_LIPSCHITZ = {net: dict(zip([("summer", 0.0), ("winter", 0.0), ("summer", 0.1), ("winter", 0.1)], v))
                    for net, v in _L.items()}
TABLE4_SIMILARITY = {net: dict(zip([("summer", 0.1), ("winter", 0.1)], v)) for net, v in _S.items()}

#: Table V: mean |corr| of neural activity with road curvature (mean, std over episodes), noise-free
TABLE5 = {
    "ltc-ncp19": {"summer": (0.662, 0.290), "winter": (0.636, 0.279)},
    "ltc-fully19": {"summer": (0.661, 0.307), "winter": (0.698, 0.270)},
    "ctrnn-ncp19": {"summer": (0.649, 0.316), "winter": (0.630, 0.293)},
    "ctrnn-ncp64": {"summer": (0.568, 0.313), "winter": (0.524, 0.282)},
    "ctrnn-fully64": {"summer": (0.395, 0.282), "winter": (0.321, 0.254)},
}
