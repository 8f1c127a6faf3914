"""The paper's PD law with model feed-forward (§V), as the example lockstep controllers answer with it:

    u = -K_P (q - q^d) - K_V (q̇ - q̇^d) + M(q^d) q̈^d + C(q^d, q̇^d) q̇^d + G(q^d)

from the reduced model the server sends at the reference (`model_ref`). With the default gains and
the same operations in the same order as the server's, an external run equals the built-in `pd` one.
"""

from __future__ import annotations

KP = [25.02, 25.02, 5.92, 6.14, 5.92]
KV = [16.68, 16.68, 3.945, 4.095, 3.945]


def pd_law(req: dict, kp=KP, kv=KV) -> list[float]:
    """The PD law for one control request (the same operations, in the same order, as the server's)."""
    m, bias = req["model_ref"]["mass"], req["model_ref"]["bias"]
    qdd = req["qdd_ref"]
    u = []
    for i in range(5):
        e = req["q"][i] - req["q_ref"][i]
        ed = req["qd"][i] - req["qd_ref"][i]
        ff = 0.0
        for j in range(5):
            ff += m[i][j] * qdd[j]
        u.append(-kp[i] * e - kv[i] * ed + ff + bias[i])
    return u
