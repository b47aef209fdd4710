"""Reference drivers: privileged controllers that read the world's state instead of the camera.

They calibrate every closed-loop figure on the same roads and spawns as the networks:
- ``expert``: roadsim's expert without its human-like noise (curvature feed-forward with preview
  plus lateral and heading feedback, synbench.roadsim.expert);
- ``feedforward``: the road curvature ahead alone (the expert's feed-forward term, no feedback):
  what a policy that only reads the road's bend, and never corrects its position, achieves;
- ``zero``: curvature 0 (straight ahead) — the floor a policy must beat.

They drive any world with ``expert(noisy=False)`` and ``feedforward()`` (N,) 1/m: roadsim's Fleet (the road's
curvature ahead) and sim=vista's VistaWorld (the recorded curvature ahead, with the same gains and feedback on
its lane-centre offsets; synbench.sim.vista_adapter).

A driver has the step API of synbench.policy.Policy (``reset``, ``step``) over one noise group's
slice of the world's cars; it sees no frames (none are rendered for it), so camera noise does not
change what it does and the references stage drives it noise-free only.
"""
from __future__ import annotations

import numpy as np

from synbench.errors import UserError

REFERENCES = ("expert", "feedforward", "zero")


class ReferenceDriver:
    """A privileged driver of kind ``kind`` (see REFERENCES); ``for_group`` binds it to a world."""

    neurons = [("x_0", "motor")]        # the command itself, recorded as the one "neuron"
    needs_frames = False                # the closed loop skips rendering for it

    def __init__(self, kind: str, input_size: tuple[int, int], world=None, rows: slice = slice(0, 0)):
        if kind not in REFERENCES:
            raise UserError(f"reference driver {kind!r} is not valid; valid: {', '.join(REFERENCES)}")
        self.kind, self.input_size, self.world, self.rows = kind, tuple(input_size), world, rows

    def for_group(self, world, group: int, episodes: int) -> "ReferenceDriver":
        """The driver of cars group*episodes .. (group+1)*episodes - 1 of ``world``."""
        if self.kind != "zero" and not hasattr(world, self.kind):
            raise UserError(f"reference driver {self.kind!r} needs a world with its state (roadsim, vista), "
                            f"not {type(world).__name__}")
        return ReferenceDriver(self.kind, self.input_size, world, slice(group * episodes, (group + 1) * episodes))

    def reset(self, batch_size: int) -> None:
        pass

    def step(self, frames, noise_std: float = 0.0, generators=None):
        """-> kappa (B,) float64 1/m and the command as a (B, 1) float32 "state"."""
        w = self.world
        if self.kind == "expert":
            kappa = w.expert(noisy=False)[self.rows]
        elif self.kind == "feedforward":
            kappa = w.feedforward()[self.rows]
        else:
            kappa = np.zeros(self.rows.stop - self.rows.start)
        kappa = np.asarray(kappa, np.float64)
        return kappa, kappa[:, None].astype(np.float32)
