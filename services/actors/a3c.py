"""The A3C worker's mathematics, top to bottom: returns, losses, the gradient to push.

Paper (Sartoretti et al. 2018, after Mnih et al. 2016), for a rollout s_0..s_{T-1}:

* Bootstrapped discounted return (the target of Eq. 10)::

      R_t = r_t + gamma * R_{t+1},   R_T = V(s_T)  (0 if the episode terminated)

* Value loss (Eq. 10)::

      L_V = mean_t (R_t - V(s_t))^2

* Policy loss with entropy bonus (Eq. 9), advantage A_t = R_t - V(s_t) held constant::

      L_pi = -mean_t [ w_t log pi(a_t | s_t) + beta H(pi(. | s_t)) ]

  with ``w_t = A_t`` for the paper's on-policy loss (``policy_loss="a3c"``). On *logged*
  actions that term has no minimum: for ``A_t < 0`` it lowers log pi(a_t) without bound. The
  off-policy choices (:data:`~seasnake.services.actors.settings.PolicyLoss`) use a weight that is
  never
  negative (``awr``: ``min(exp(z_t / beta_w), w_max)`` with z_t the batch-standardized
  advantage; ``crr_binary``: ``1[A_t > 0]``), so the term is a weighted log-likelihood,
  bounded below by 0, or ``truncated_is``:
  ``w_t = pi(a_t|s_t) A_t`` (held constant), whose gradient ``A_t grad pi(a_t|s_t)`` vanishes as
  ``pi(a_t) -> 0``.

* Logged episodes cut at 89 steps are not terminated (the robot kept going), and the window's
  state has no clock of the cut, so their value target is the lambda-return
  (:func:`lambda_returns`), bootstrapped from V at the episode's last state.

The actor minimises ``L_pi + value_coef * L_V`` on its own copy of the weights and sends the
gradient (``ActorCritic.flat_grads`` order) to the learner, which applies it with Adam.
Means rather than the paper's sums keep the gradient's scale independent of the rollout length.

Row policies (the snake's 6 windows sharing one network) are handled by giving observations a
row axis: ``obs (T, rows, obs_dim)``, ``actions (T, rows)``, one shared reward per step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from seasnake.common.model import ActorCritic
from seasnake.services.actors.settings import A3CSettings


def discounted_returns(
    rewards: np.ndarray,
    bootstrap: np.ndarray | float,
    gamma: float,
    dones: np.ndarray | None = None,
) -> np.ndarray:
    """``R_t = r_t + gamma * R_{t+1}`` backwards from ``R_T = bootstrap``.

    ``rewards``: ``(T,)`` or ``(T, rows)``; ``bootstrap``: scalar or ``(rows,)``; ``dones``
    ``(T,)`` marks steps after which the episode ended (the return does not look past them).
    The result has shape ``(T,)`` or ``(T, rows)`` (float64).
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    if rewards.ndim == 1 and np.ndim(bootstrap) == 1:
        raise ValueError("a per-row bootstrap needs (T, rows) rewards")
    running = np.broadcast_to(np.asarray(bootstrap, dtype=np.float64), rewards.shape[1:]).copy()
    out = np.empty(rewards.shape, dtype=np.float64)
    for t in range(len(rewards) - 1, -1, -1):
        if dones is not None and dones[t]:
            running = np.zeros_like(running)
        running = rewards[t] + gamma * running
        out[t] = running
    return out


@dataclass
class LossStats:
    """What one gradient was made of (sent with it, for the learner's logs)."""

    policy_loss: float
    value_loss: float
    entropy: float
    grad_norm: float


def lambda_returns(rewards: np.ndarray, values: np.ndarray, gamma: float, lam: float) -> np.ndarray:
    """TD(lambda) targets of K cut (not terminated) episodes: ``rewards, values (K, L)`` ->
    ``(K, L-1)``, bootstrapped from ``values[:, L-1]``, the last state's value::

        R_t = r_t + gamma ((1 - lam) V(s_{t+1}) + lam R_{t+1}),   R_{L-1} = V(s_{L-1})

    ``lam = 1`` is the discounted return plus ``gamma^(L-1-t) V(s_{L-1})``; ``lam = 0`` is
    one-step TD.
    """
    rewards = np.asarray(rewards, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if rewards.shape != values.shape or rewards.ndim != 2 or rewards.shape[1] < 2:
        raise ValueError(
            f"need (K, L >= 2) rewards and values, got {rewards.shape}, {values.shape}"
        )
    length = rewards.shape[1]
    out = np.empty((rewards.shape[0], length - 1), dtype=np.float64)
    running = values[:, -1]
    for t in range(length - 2, -1, -1):
        running = rewards[:, t] + gamma * ((1 - lam) * values[:, t + 1] + lam * running)
        out[:, t] = running
    return out


def policy_weights(
    advantage: torch.Tensor, log_prob: torch.Tensor, settings: A3CSettings
) -> torch.Tensor:
    """``w_t`` of ``L_pi = -mean w_t log pi(a_t|s_t)`` for ``settings.policy_loss`` (constant:
    no gradient flows through it)."""
    advantage = advantage.detach()
    kind = settings.policy_loss
    if kind == "a3c":
        return advantage
    if kind == "awr":
        # Standardized in the batch: the weights rank the logged actions by how much better
        # than this batch's typical one they did, whatever the critic's current bias and scale.
        if advantage.numel() > 1:
            advantage = (advantage - advantage.mean()) / (advantage.std() + 1e-8)
        scaled = advantage / settings.awr_beta
        return torch.exp(scaled.clamp(max=math.log(settings.max_weight)))
    if kind == "crr_binary":
        return (advantage > 0).to(advantage.dtype)
    if kind == "truncated_is":
        return log_prob.detach().exp().clamp(max=1.0) * advantage
    raise ValueError(f"unknown policy loss {kind!r}")


def a3c_loss(
    model: ActorCritic,
    obs: torch.Tensor,
    actions: torch.Tensor,
    returns: torch.Tensor,
    settings: A3CSettings,
) -> tuple[torch.Tensor, LossStats]:
    """The loss for a flat batch: ``obs (B, obs_dim)``, ``actions (B,)`` or ``(B, act_dim)``,
    ``returns (B,)``; the policy term is ``settings.policy_loss`` (the paper's by default)."""
    dist, values = model(obs)
    log_prob = dist.log_prob(actions)
    entropy = dist.entropy()
    if model.spec.action_kind == "continuous":
        log_prob, entropy = log_prob.sum(-1), entropy.sum(-1)
    weights = policy_weights(returns - values, log_prob, settings)
    policy_loss = -(log_prob * weights).mean() - settings.entropy_coef * entropy.mean()
    value_loss = (returns - values).pow(2).mean()
    loss = policy_loss + settings.value_coef * value_loss
    stats = LossStats(
        policy_loss=float(policy_loss.detach()), value_loss=float(value_loss.detach()),
        entropy=float(entropy.mean().detach()), grad_norm=0.0,
    )  # fmt: skip
    return loss, stats


@torch.no_grad()
def state_values(model: ActorCritic, obs: np.ndarray) -> np.ndarray:
    """V(s), flat: one value per ``obs_dim``-sized observation (per row for row policies)."""
    x = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(-1, model.spec.obs_dim)
    _, value = model(x)
    return value.numpy().astype(np.float64)


def compute_gradient(
    model: ActorCritic,
    obs: np.ndarray,
    actions: np.ndarray,
    returns: np.ndarray,
    settings: A3CSettings,
) -> tuple[np.ndarray, LossStats]:
    """The flat gradient of the loss at the model's current weights (the model is unchanged).

    ``obs``/``actions``/``returns`` may carry extra leading axes (time, rows, episodes); they are
    flattened into one batch.
    """
    returns_t = torch.as_tensor(np.asarray(returns, dtype=np.float32)).reshape(-1)
    obs_t = torch.as_tensor(np.asarray(obs, dtype=np.float32)).reshape(-1, model.spec.obs_dim)
    if model.spec.action_kind == "discrete":
        actions_t = torch.as_tensor(np.asarray(actions, dtype=np.int64)).reshape(-1)
    else:
        actions_t = torch.as_tensor(np.asarray(actions, dtype=np.float32)).reshape(
            -1, model.spec.action_dim
        )
    if not len(obs_t) == len(actions_t) == len(returns_t):
        raise ValueError(
            f"batch sizes differ: obs {len(obs_t)}, actions {len(actions_t)}, "
            f"returns {len(returns_t)}"
        )
    model.zero_grad(set_to_none=True)
    loss, stats = a3c_loss(model, obs_t, actions_t, returns_t, settings)
    loss.backward()
    max_norm = settings.max_grad_norm if settings.max_grad_norm is not None else float("inf")
    stats.grad_norm = float(torch.nn.utils.clip_grad_norm_(model.parameters(), max_norm))
    grad = model.flat_grads()
    model.zero_grad(set_to_none=True)
    return grad, stats


@dataclass
class Rollout:
    """Up to n steps of one environment copy, ready for :func:`compute_gradient`.

    ``obs`` ``(T, *obs)``, ``actions`` ``(T, ...)``, ``rewards`` ``(T,)``, ``dones`` ``(T,)``
    (terminated: no bootstrap past it), ``last_obs`` the observation after the last step (the
    bootstrap state), ``last_done`` whether the last step terminated the episode.
    """

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    last_obs: np.ndarray
    last_done: bool

    def returns(self, model: ActorCritic, gamma: float) -> np.ndarray:
        """Bootstrapped discounted returns; per row when ``obs`` is ``(T, rows, obs_dim)`` (the
        rows share the reward but each has its own value)."""
        per_row = bool(model.spec.rows) and self.obs.ndim == 3
        bootstrap: np.ndarray | float = 0.0
        if not self.last_done:
            values = state_values(model, self.last_obs)
            bootstrap = values if per_row else float(values[0])
        rewards = self.rewards
        if per_row:
            rewards = np.repeat(rewards[:, None], self.obs.shape[1], axis=1)
        return discounted_returns(rewards, bootstrap, gamma, self.dones)


class RolloutBuilder:
    """Collects the steps of one rollout (the environment loop appends, the worker drains)."""

    def __init__(self) -> None:
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.dones: list[bool] = []

    def __len__(self) -> int:
        return len(self.rewards)

    def append(self, obs: np.ndarray, action: np.ndarray, reward: float, done: bool) -> None:
        self.obs.append(np.asarray(obs, dtype=np.float32))
        self.actions.append(np.asarray(action))
        self.rewards.append(float(reward))
        self.dones.append(bool(done))

    def drain(self, last_obs: np.ndarray, last_done: bool) -> Rollout:
        rollout = Rollout(
            obs=np.stack(self.obs),
            actions=np.stack(self.actions),
            rewards=np.asarray(self.rewards, dtype=np.float64),
            dones=np.asarray(self.dones, dtype=bool),
            last_obs=np.asarray(last_obs, dtype=np.float32),
            last_done=last_done,
        )
        self.__init__()
        return rollout
