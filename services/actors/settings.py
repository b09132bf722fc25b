"""Every setting of an A3C actor in one model, with the paper's values as defaults.

Sartoretti et al. (ICRA 2018): gamma 0.995, entropy weight 0.01, a global update at the end of
each 89-step episode. The learning rate (Adam, 1e-4 in the paper) belongs to the learner
(``seasnake learner --lr``), because the actors only compute gradients.

The paper applied its on-policy loss (Eq. 9) to the logged actions of compliant trials too. On
logged data that loss has no minimum (a logged action with a negative advantage is pushed towards
log pi = -inf) and our offline training diverged with it (``docs/results.md``), so actors that
learn from logged trials use ``offline_policy_loss``, a weighted imitation of the logged actions
whose weights are never negative; ``policy_loss`` stays the paper's for an actor's own rollouts.

Each actor process has one settings class below (``EnvActorSettings``, ...; environment
``SEASNAKE_*``), from which ``cli/actor.py`` derives its flags, so every default is written once.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field
from pydantic_settings import SettingsConfigDict

from seasnake.common.settings import ProcessSettings
from seasnake.common.window_mdp import (
    DEFAULT_LABELS,
    DEFAULT_REWARD,
    EPISODE_LENGTH,
    LabelKind,
    RewardKind,
)
from seasnake.services.learner.client_settings import LearnerClientSettings

#: ``a3c``: the paper's ``log pi(a|s) A`` (Eq. 9), for on-policy rollouts.
#: ``awr``: advantage-weighted regression, ``min(exp(z / beta), max_weight) log pi``, z the
#: batch-standardized advantage ``(A - mean A) / std A``.
#: ``crr_binary``: critic-regularized regression's indicator, ``1[A > 0] log pi``.
#: ``truncated_is``: ``min(1, pi/mu) log pi A`` with mu = 1, the logged controller being
#: deterministic: the weight is ``pi(a|s)`` itself (V-trace/ACER's truncation never acts).
PolicyLoss = Literal["a3c", "awr", "crr_binary", "truncated_is"]


class A3CSettings(BaseModel):
    """The A3C worker's hyperparameters (paper Eq. 9-10, and the loss for logged data)."""

    gamma: float = Field(default=0.995, gt=0, le=1, description="discount factor")
    n_steps: int = Field(
        default=EPISODE_LENGTH,
        ge=1,
        le=100_000,
        description="rollout length (or an episode's end)",
    )
    entropy_coef: float = Field(default=0.01, ge=0, description="entropy bonus weight (beta)")
    value_coef: float = Field(default=0.5, ge=0, description="weight of the value loss")
    max_grad_norm: float | None = Field(
        default=None,
        gt=0,
        description="clip the gradient's norm before pushing it (None: off; the learner clips)",
    )
    policy_loss: PolicyLoss = Field(
        default="a3c", description="policy term on the actor's own rollouts (paper: a3c)"
    )
    offline_policy_loss: PolicyLoss = Field(
        default="awr", description="policy term on logged trial episodes (offline actors)"
    )
    awr_beta: float = Field(
        default=1.0, gt=0, description="awr temperature (of the standardized advantage)"
    )
    max_weight: float = Field(default=20.0, gt=0, description="clip of the awr weights")
    offline_lambda: float | None = Field(
        default=0.95,
        ge=0,
        le=1,
        description="logged episodes: lambda-return bootstrapped from V at the episode's last "
        "state (the step is then only a bootstrap); None: the paper's return to the episode's "
        "end, as if the 89-step cut were a termination",
    )

    def for_logged_data(self) -> A3CSettings:
        """These settings with the policy term meant for logged (off-policy) episodes."""
        return self.model_copy(update={"policy_loss": self.offline_policy_loss})


class BusClientSettings(BaseModel):
    """Bounds of the replay clients' buffers and backoff while a peer is away (the learner
    client's are ``services.learner.client.LearnerClientSettings``)."""

    transition_batch: int = Field(default=256, ge=1, description="transitions per replay frame")
    max_pending_batches: int = Field(default=64, ge=1, description="kept while no replay")
    backoff_initial_s: float = Field(default=0.1, gt=0)
    backoff_max_s: float = Field(default=5.0, gt=0)
    weights_timeout_s: float = Field(
        default=2.0, gt=0, description="a get to replay (episodes) gives up after this"
    )


# --- one settings class per actor process (``seasnake actor KIND`` derives its flags) --------


class ActorSettings(ProcessSettings):
    """What every actor process has: ``SEASNAKE_*`` variables (``SEASNAKE_ACTOR_ID``, ...);
    nested models by ``__`` (``SEASNAKE_LEARNER_CLIENT__MAX_AHEAD=4``)."""

    model_config = SettingsConfigDict(
        env_prefix="SEASNAKE_", extra="ignore", validate_default=True, env_nested_delimiter="__"
    )

    actor_id: str | None = Field(default=None, description="default: KIND-HOST-PID")


class A3CActorSettings(ActorSettings, A3CSettings):
    """An actor that computes A3C gradients: the A3C knobs and its learner client's."""

    learner_client: LearnerClientSettings = Field(default_factory=LearnerClientSettings)
    replay_client: BusClientSettings = Field(default_factory=BusClientSettings)

    def a3c(self) -> A3CSettings:
        """The A3C hyperparameters alone (what ``a3c.compute_gradient`` takes)."""
        return A3CSettings.model_validate(self.model_dump(include=set(A3CSettings.model_fields)))


class EnvActorSettings(A3CActorSettings):
    """``seasnake actor env``: one gymnasium environment copy as an A3C worker."""

    env_id: str = Field(default="seasnake/SnakeWindows-v0", description="gymnasium id")
    env_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="gymnasium.make keyword arguments (JSON)"
    )
    seed: int | None = Field(default=None, description="seed of the first reset")
    max_steps: int | None = Field(default=None, ge=1, description="stop after this many steps")
    explore: bool = Field(
        default=False,
        description="act for the replay learner (--kind ddpg): deterministic policy + noise, "
        "stream transitions, no gradients",
    )
    exploration: dict[str, Any] = Field(
        default_factory=dict,
        description='with explore: ExplorationSettings fields as JSON, e.g. {"noise": "ou"}',
    )


class WindowActorSettings(A3CActorSettings):
    """``seasnake actor window``: the A3C worker of one window of a body."""

    window: int | None = Field(
        default=None, ge=0, lt=64, description="window index (default: the replica number)"
    )
    replica: int = Field(default=0, ge=0, description="replica number (set by seasnake up)")
    body_id: str = Field(default="body-0", description="the body whose window this is")

    def window_index(self) -> int:
        return self.replica if self.window is None else self.window


class OfflineActorSettings(A3CActorSettings):
    """``seasnake actor offline``: A3C gradients on trial episodes sampled from replay."""

    window: int | None = Field(default=None, ge=0, lt=64, description="window (default: all)")
    episodes: int = Field(
        default=6,
        ge=1,
        description="random starts per gradient (each of all windows, or of --window): the "
        "awr weights rank a batch's advantages, so it must span several trials",
    )
    length: int = Field(default=EPISODE_LENGTH, ge=1, description="episode length")
    trial_source: Literal["hardware", "sim"] | None = Field(
        default=None, description="sample trials of this source only (default: any)"
    )
    seed: int | None = Field(default=None, description="seed of the episode sampling")
    reward: RewardKind = Field(
        default=DEFAULT_REWARD, description="the episodes' reward (window_mdp.REWARD_KINDS)"
    )
    labels: LabelKind = Field(
        default=DEFAULT_LABELS, description="compliant trials' action labels (resync, tracker)"
    )

    def a3c(self) -> A3CSettings:
        return super().a3c().model_copy(update={"n_steps": self.length})


class BodySettings(ActorSettings):
    """``seasnake actor body``: one simulated snake whose windows are ``window`` actors."""

    body_id: str = Field(default="body-0", description="the body's id (its windows use it)")
    env_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="gymnasium.make keyword arguments (JSON)"
    )
    seed: int | None = Field(default=None, description="seed of the simulator")
    deadline_s: float = Field(default=0.05, ge=0.001, description="seconds per control step")
    max_steps: int | None = Field(default=None, ge=1, description="stop after this many steps")
    replay_client: BusClientSettings = Field(default_factory=BusClientSettings)


class RecorderSettings(ActorSettings):
    """``seasnake actor recorder``: compliant-controller trials uploaded to replay."""

    seconds: float = Field(default=15.0, ge=0.1, description="length of each trial")
    seed: int = Field(default=0, description="seed of the first trial")
    max_trials: int | None = Field(default=None, ge=1, description="stop after this many")
