"""``WristPolicy``: LeRobot's policy interface over wrist's runtime.

One ``wrist.Policy`` per environment of a batch holds that environment's observation and action
queues (LeRobot's ``select_action`` semantics, computed by the runtime); the inputs reach it
raw, as the environment gives them: the blob normalises them itself, and its actions come out
unnormalised, so the processors of this policy type apply no normalisation.
"""

from __future__ import annotations

import os
import time
from collections import deque
from pathlib import Path

import numpy as np
import torch
from torch import Tensor

from lerobot.configs.types import FeatureType
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

from .configuration_wrist import WristConfig

try:
    import wrist
except ImportError as e:  # pragma: no cover - a clear message instead of a bare import error
    raise ImportError(
        "lerobot_policy_wrist needs the `wrist` Python module: `pip install ./python` from the "
        "wrist repository"
    ) from e


def _resolve(path: str, root: Path | None) -> str:
    p = Path(os.path.expanduser(path))
    if not p.is_absolute() and root is not None:
        p = root / p
    return str(p)


class WristPolicy(PreTrainedPolicy):
    """A wrist blob behind LeRobot's ``PreTrainedPolicy`` (inference only)."""

    config_class = WristConfig
    name = "wrist"

    def __init__(self, config: WristConfig, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        root = Path(config.pretrained_path) if config.pretrained_path else None
        self.blob_path = _resolve(config.blob, root)
        self._blob = wrist.Blob(self.blob_path)  # one copy, shared by every environment's policy
        self._trust = None
        if config.trusted_keys:
            self._trust = dict(
                trusted_keys=[_resolve(k, root) for k in config.trusted_keys],
                revoked_keys=[_resolve(k, root) for k in config.revoked_keys] or None,
                min_counter=config.min_counter,
                policy_id=config.policy_id,
            )
        elif config.revoked_keys or config.min_counter or config.policy_id:
            raise ValueError("revoked_keys, min_counter and policy_id need trusted_keys")
        wrist.set_threads(config.threads)
        self._engines: list[wrist.Policy] = [self._make_engine()]
        if config.noise == "wrist":
            self._engines[0].set_seed(config.seed)
        self._check_against_blob(self._engines[0])
        self._image_keys = list(config.image_features)
        self._history: deque[dict[str, Tensor]] = deque(maxlen=config.n_obs_steps)
        # seconds of each select_action call's runtime work (for latency reports)
        self.call_seconds: list[float] = []

    def _make_engine(self) -> "wrist.Policy":
        # The signature is verified once, by the first engine: the others share the same
        # immutable wrist.Blob, whose bytes cannot change after that check.
        if self._trust is not None and not getattr(self, "_engines", None):
            return wrist.Policy(self._blob, **self._trust)
        return wrist.Policy(self._blob)

    def _check_against_blob(self, e: "wrist.Policy") -> None:
        c = self.config
        problems = []
        for name, ours, blob in (
            ("n_obs_steps", c.n_obs_steps, e.n_obs_steps),
            ("horizon", c.horizon, e.horizon),
            ("n_action_steps", c.n_action_steps, e.n_action_steps),
            ("cameras", len(c.image_features), len(e.cameras)),
        ):
            if ours != blob:
                problems.append(f"{name}: config {ours}, blob {blob}")
        st = c.robot_state_feature
        if (st.shape[0] if st else 0) != e.state_dim:
            problems.append(f"observation.state: config {st.shape if st else None}, blob ({e.state_dim},)")
        env = c.env_state_feature
        if (env.shape[0] if env else 0) != e.env_state_dim:
            problems.append(
                f"observation.environment_state: config {env.shape if env else None}, blob ({e.env_state_dim},)"
            )
        if c.action_feature.shape[0] != e.action_dim:
            problems.append(f"action: config {c.action_feature.shape}, blob ({e.action_dim},)")
        if e.image_shape is not None:
            h, w, _ = e.image_shape
            for key, ft in c.image_features.items():
                if tuple(ft.shape) != (3, h, w):
                    problems.append(f"{key}: config {tuple(ft.shape)}, blob (3, {h}, {w})")
        if problems:
            raise ValueError(f"the wrist config disagrees with its blob {self.blob_path}: " + "; ".join(problems))

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path, *, config: WristConfig | None = None, **kwargs):
        """Loads the policy folder (``config.json`` and the blob it names; no weights file)."""
        if config is None:
            config = WristConfig.from_pretrained(pretrained_name_or_path)
        if config.pretrained_path is None:
            config.pretrained_path = Path(pretrained_name_or_path)
        policy = cls(config)
        policy.eval()
        return policy

    def get_optim_params(self):
        raise NotImplementedError("a wrist policy is not trainable")

    def forward(self, batch):
        raise NotImplementedError("a wrist policy is not trainable (no loss)")

    def reset(self):
        for e in self._engines:
            e.reset()
        self._history.clear()

    def drop_queued_actions(self) -> None:
        raise NotImplementedError("wrist's runtime keeps its action queue; call reset() instead")

    def _ensure(self, batch_size: int) -> None:
        while len(self._engines) < batch_size:
            e = self._make_engine()
            if self.config.noise == "wrist":
                e.set_seed(self.config.seed + len(self._engines))
            self._engines.append(e)

    def _inputs(self, batch: dict[str, Tensor], b: int):
        """Engine b's (images, state, env_state) from a (preprocessed) LeRobot batch."""
        images = []
        for key in self._image_keys:
            x = batch[key][b]  # float [0, 1], (..., 3, H, W)
            u8 = (x * 255.0).round().clamp(0, 255).to(torch.uint8)
            images.append(np.ascontiguousarray(u8.movedim(-3, -1).cpu().numpy()))
        state = batch[OBS_STATE][b].detach().cpu().numpy().astype(np.float32, copy=False)
        env = None
        if OBS_ENV_STATE in batch and self.config.env_state_feature is not None:
            env = batch[OBS_ENV_STATE][b].detach().cpu().numpy().astype(np.float32, copy=False)
        return images, state, env

    def _chunk_noise(self, batch_size: int) -> Tensor | None:
        """LeRobot's draw for a chunk (DiffusionModel.conditional_sample), when torch is the source."""
        if self.config.noise != "torch":
            return None
        a = self.config.action_feature.shape[0]
        return torch.randn(size=(batch_size, self.config.horizon, a), dtype=torch.float32, device="cpu")

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        """The next action of every environment of the batch, (B, action_dim), unnormalised.

        ``noise`` (B, horizon, action_dim) replaces the chunk's initial noise when this call
        computes a chunk (every engine's queue is empty); otherwise it is ignored.
        """
        bsz = batch[OBS_STATE].shape[0]
        self._ensure(bsz)
        self._history.append({k: v for k, v in batch.items() if isinstance(v, Tensor)})
        engines = self._engines[:bsz]
        needs_chunk = engines[0].queued_actions == 0
        if needs_chunk and noise is None:
            noise = self._chunk_noise(bsz)
        out = np.empty((bsz, self.config.action_feature.shape[0]), dtype=np.float32)
        t0 = time.perf_counter()
        for b, e in enumerate(engines):
            images, state, env = self._inputs(batch, b)
            nb = None
            if needs_chunk and noise is not None:
                nb = np.ascontiguousarray(noise[b].detach().cpu().numpy().astype(np.float32, copy=False))
            out[b] = e.select_action(images, state, env, nb)
        self.call_seconds.append(time.perf_counter() - t0)
        return torch.from_numpy(out)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], noise: Tensor | None = None, **kwargs) -> Tensor:
        """The whole chunk (B, horizon, action_dim), unnormalised, the queues untouched.

        Inputs with an observation-step axis ((B, n_obs_steps, ...), as a dataloader gives them)
        are used as the window; single observations (B, ...) are stacked with the ones
        ``select_action`` has seen (LeRobot's online mode), the oldest repeated to fill it.
        """
        n = self.config.n_obs_steps
        state = batch[OBS_STATE]
        if state.dim() == 2:
            hist = list(self._history) + [{k: v for k, v in batch.items() if isinstance(v, Tensor)}]
            hist = hist[-n:]
            hist = [hist[0]] * (n - len(hist)) + hist
            keys = [OBS_STATE, *self._image_keys] + ([OBS_ENV_STATE] if self.config.env_state_feature else [])
            batch = {k: torch.stack([h[k] for h in hist], dim=1) for k in keys}
        bsz = batch[OBS_STATE].shape[0]
        self._ensure(bsz)
        if noise is None:
            noise = self._chunk_noise(bsz)
        out = []
        for b, e in enumerate(self._engines[:bsz]):
            images, st, env = self._inputs(batch, b)
            nb = None if noise is None else np.ascontiguousarray(noise[b].cpu().numpy().astype(np.float32))
            out.append(e.predict_chunk(images, st, env, nb))
        return torch.from_numpy(np.stack(out))

    @staticmethod
    def features_of(engine: "wrist.Policy") -> dict:
        """LeRobot input/output features (as config.json writes them) of a wrist policy."""
        inputs = {}
        if engine.image_shape is not None:
            h, w, _ = engine.image_shape
            for key in engine.cameras:
                inputs[key] = {"type": FeatureType.VISUAL.value, "shape": [3, h, w]}
        if engine.env_state_dim:
            inputs[OBS_ENV_STATE] = {"type": FeatureType.ENV.value, "shape": [engine.env_state_dim]}
        inputs[OBS_STATE] = {"type": FeatureType.STATE.value, "shape": [engine.state_dim]}
        outputs = {ACTION: {"type": FeatureType.ACTION.value, "shape": [engine.action_dim]}}
        return {"input_features": inputs, "output_features": outputs}
