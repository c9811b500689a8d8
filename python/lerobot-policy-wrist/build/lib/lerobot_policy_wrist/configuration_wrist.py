"""The ``wrist`` policy type: a config that points at a wrist blob."""

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType

NOISE_SOURCES = ("torch", "wrist")


@PreTrainedConfig.register_subclass("wrist")
@dataclass
class WristConfig(PreTrainedConfig):
    """A wrist blob as a LeRobot policy.

    The blob carries the model, its normalisation statistics and its DDIM schedule; the
    features, ``n_obs_steps``, ``horizon`` and ``n_action_steps`` here describe it to LeRobot and
    are checked against the blob when the policy is made (``wrist export-lerobot`` writes them).

    Args:
        blob: the blob's path, relative to the policy folder unless absolute.
        trusted_keys: public keys (``wrist keygen``'s ``.pub`` files, relative to the folder
            unless absolute); when given, the blob must be signed by one of them.
        revoked_keys: signers refused even if trusted.
        min_counter: the lowest security counter accepted (anti-rollback).
        policy_id: the policy identity the signature must carry, or None for any.
        noise: where each chunk's initial noise comes from: ``"torch"`` draws
            ``torch.randn((batch, horizon, action_dim))`` from torch's global generator at every
            chunk, exactly as LeRobot's diffusion policy does (so a seeded ``lerobot-eval``
            gives wrist the noise PyTorch would have had); ``"wrist"`` uses the runtime's own
            seeded generator (``seed``), as on the device.
        seed: the runtime generator's seed (``noise="wrist"``); environment b of a batch uses
            ``seed + b``.
        threads: wrist kernel threads (the calling thread included).
    """

    blob: str = "policy.blob"
    trusted_keys: list[str] = field(default_factory=list)
    revoked_keys: list[str] = field(default_factory=list)
    min_counter: int = 0
    policy_id: str | None = None
    noise: str = "torch"
    seed: int = 0
    threads: int = 1
    n_obs_steps: int = 2
    horizon: int = 16
    n_action_steps: int = 8
    # the checkpoint the blob was converted from, and how (informational)
    source: str | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.noise not in NOISE_SOURCES:
            raise ValueError(f"noise must be one of {NOISE_SOURCES}, got {self.noise!r}")
        if self.threads < 1:
            raise ValueError(f"threads must be at least 1, got {self.threads}")

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1 - self.n_obs_steps + self.horizon))

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self):
        raise NotImplementedError(
            "a wrist policy runs a converted blob and is not trainable: train the LeRobot policy, "
            "then `wrist convert` it"
        )

    def get_scheduler_preset(self):
        return None

    def validate_features(self) -> None:
        if not self.image_features and self.env_state_feature is None:
            raise ValueError(
                "a wrist policy needs an image (observation.image*) or an environment state "
                "(observation.environment_state) among its input_features"
            )
        if self.action_feature is None:
            raise ValueError("a wrist policy needs an `action` output feature")
        for key, ft in self.input_features.items():
            if ft.type not in (FeatureType.VISUAL, FeatureType.STATE, FeatureType.ENV):
                raise ValueError(f"input feature {key}: wrist reads VISUAL, STATE and ENV features, not {ft.type}")
