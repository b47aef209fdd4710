"""synbench: chemical (LTC) versus electrical (CT-RNN) synapses, NCP versus all-to-all wiring,
measured on camera-based lane keeping."""
from synbench.version import __version__  # noqa: F401


def load_policy(path, device="cpu"):
    """Load a trained policy from a checkpoint; see :mod:`synbench.policy`."""
    from synbench.policy import load_policy as _load
    return _load(path, device=device)
