"""wrist: a no_std, heap-free runtime for LeRobot diffusion policies, from Python.

    import numpy as np, wrist
    p = wrist.Policy("policy.blob")            # or bytes; trusted_keys=[...] for signed blobs
    p.reset()
    action = p.select_action([], state, env_state)   # float32 (action_dim,)

See docs/python.md in the repository.
"""

from ._wrist import (  # noqa: F401
    Blob,
    BlobError,
    InputError,
    Policy,
    TrustError,
    WristError,
    __version__,
    arena_bytes,
    kernel_path,
    set_threads,
)

__all__ = [
    "Policy",
    "Blob",
    "WristError",
    "BlobError",
    "TrustError",
    "InputError",
    "arena_bytes",
    "kernel_path",
    "set_threads",
    "__version__",
]
