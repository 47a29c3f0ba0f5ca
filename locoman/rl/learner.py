"""The D4PG learner step, readable top to bottom as the paper's Algorithm 1 (learner, lines 6-10).

Barth-Maron et al. 2018 (D4PG) with the categorical critic of Bellemare et al. 2017 (C51). The
depth encoder is part of the policy module; the critic loss and the actor loss both train it
(line 1). One backward pass serves both losses: the critic head is frozen while the actor loss is
built, so the actor loss moves only the policy head and the encoder (the DPG gradient needs
dQ/da only, so the critic sees the encoder features detached on that path).
"""

from __future__ import annotations

import copy
import ctypes
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.nn import functional as F

from locoman.rl.networks import ActorCritic, Critic, ObservationLayout
from locoman.spec.training import TrainingSpec


def categorical_projection(
    next_probs: torch.Tensor, returns: torch.Tensor, discounts: torch.Tensor, atoms: torch.Tensor
) -> torch.Tensor:
    """Project the distribution of R + discount * Z (atoms z_j, probs p_j) onto the fixed atoms.

    Each shifted atom Tz_j = clip(R + discount * z_j, v_min, v_max) gives its mass to the two atoms
    around it, in proportion to closeness: weight(i <- j) = max(0, 1 - |Tz_j - z_i| / dz). A Tz_j
    exactly on an atom gives all of its mass to that atom; the mass of each row is conserved and,
    when nothing is clipped, so is the mean (linear interpolation is exact for a linear function).
    """
    delta = atoms[1] - atoms[0]
    shifted = (returns[:, None] + discounts[:, None] * atoms[None, :]).clamp(atoms[0], atoms[-1])
    weight = (1.0 - (shifted[:, :, None] - atoms[None, None, :]).abs() / delta).clamp(min=0.0)
    return torch.einsum("bj,bji->bi", next_probs, weight)


def tune_malloc() -> bool:
    """Keep freed activation memory in glibc's heap instead of returning it to the OS every step.

    DESIGN.md §6: ~40 % of a Fig. 4 update went to page faults from glibc unmapping the ~100 MB
    activations after each step. Linux/glibc only; a no-op (False) elsewhere.
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_max = -1, -4
    ok = libc.mallopt(m_mmap_max, 0)  # large blocks from the heap, not mmap (freed by munmap at once)
    ok &= libc.mallopt(m_trim_threshold, 1 << 30)  # do not give the heap top back below 1 GiB
    return bool(ok)


def random_shift(images: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """DrQ's random shift (Kostrikov et al. 2020): pad each (H, W) image by `pad` pixels with its
    edge values and crop an (H, W) window at a random integer offset, independently per image."""
    if pad <= 0:
        return images
    squeeze = images.dim() == 3
    x = images.unsqueeze(1) if squeeze else images  # (B, C, H, W)
    batch, channels, height, width = x.shape
    padded = F.pad(x, (pad, pad, pad, pad), mode="replicate")
    dy = torch.randint(0, 2 * pad + 1, (batch,), generator=generator).to(x.device)
    dx = torch.randint(0, 2 * pad + 1, (batch,), generator=generator).to(x.device)
    rows = (dy[:, None] + torch.arange(height, device=x.device)[None, :])[:, None, :, None].expand(
        batch, channels, height, width + 2 * pad
    )
    cropped = padded.gather(2, rows)
    cols = (dx[:, None] + torch.arange(width, device=x.device)[None, :])[:, None, None, :].expand(
        batch, channels, height, width
    )
    out = cropped.gather(3, cols)
    return out.squeeze(1) if squeeze else out


#: The observation key under which actors store info["privileged"] (never an input of the networks).
PRIVILEGED = "privileged"


def to_tensors(batch: dict[str, np.ndarray], device: torch.device | str = "cpu") -> dict[str, Any]:
    """Replay fields ("obs/depth", "action", ...) as tensors on `device`; obs and next_obs as dicts."""
    out: dict[str, Any] = {"obs": {}, "next_obs": {}}
    for name, array in batch.items():
        tensor = torch.from_numpy(np.ascontiguousarray(array)).to(device)
        group, _, key = name.partition("/")
        if key:
            out[group][key] = tensor.float()
        else:
            out[name] = tensor.float()
    return out


class LearnerDeviceError(ValueError):
    """The training's `device` is not one this machine has."""


def learner_device(name: str) -> torch.device:
    """The torch device of `training.device`, checked: a CUDA device this torch build and machine have."""
    device = torch.device(name)
    if device.type == "cuda":
        if not torch.cuda.is_available():
            build = f"torch {torch.__version__}" + (" (a CPU-only build)" if torch.version.cuda is None else "")
            raise LearnerDeviceError(f"training.device {name!r}: no CUDA device is available to {build}; use 'cpu'")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise LearnerDeviceError(f"training.device {name!r}: this machine has {count} CUDA device(s)")
    return device


class D4PGLearner:
    """Networks, target networks, optimiser and the update of Algorithm 1, on `spec.device`."""

    def __init__(
        self,
        layout: ObservationLayout,
        action_dim: int,
        spec: TrainingSpec,
        aux_size: int = 0,
        aux_stages: Sequence[int] = (),
        stage_alpha: Sequence[float] | None = None,
    ):
        """`stage_alpha`: TD3+BC's alpha per stage one-hot index (`residual_alpha_stages`); None: `residual_alpha`
        for every frame."""
        self.spec = spec
        self.device = learner_device(spec.device)
        torch.manual_seed(spec.seed)
        aux_size = aux_size if spec.aux_weight > 0 else 0
        self.net = ActorCritic(
            layout, action_dim, spec.atoms, spec.network, aux_size, twin=spec.twin_critic, aux_stages=aux_stages
        ).to(self.device)  # line 1-2
        self.target = copy.deepcopy(self.net).requires_grad_(False)  # line 3: theta', w' <- theta, w
        # `policy_average`: the Polyak-averaged policy that is evaluated and shipped (None: the policy itself)
        self.average = None if spec.policy_average is None else copy.deepcopy(self.net.policy).requires_grad_(False)
        self.atoms = torch.linspace(*spec.support(), spec.atoms, device=self.device)
        self.stage_alpha = None
        if stage_alpha is not None:
            if "stage" not in layout or len(stage_alpha) != layout["stage"][0]:
                raise ValueError(f"stage_alpha: {len(stage_alpha)} values, one per stage of the stage one-hot needed")
            self.stage_alpha = torch.tensor(list(stage_alpha), dtype=torch.float32, device=self.device)
        encoder, policy_head, critic = self.net.policy.encoder, self.net.policy.head, self.net.critic
        self.groups = {
            "encoder": list(encoder.parameters()),
            "policy": list(policy_head.parameters()),
            "critic": list(critic.parameters()),
        }
        if self.net.critic2 is not None:
            self.groups["critic"] += list(self.net.critic2.parameters())
        estimate = []  # the state estimate: its head, and with network.estimator 'separate' its encoder
        if self.net.policy.estimator is not None:
            estimate += list(self.net.policy.estimator.parameters())
        if self.net.policy.estimator_encoder is not None:
            estimate += list(self.net.policy.estimator_encoder.parameters())
        if estimate and spec.aux_lr is not None:  # a rate (and gradient clipping) of its own
            self.groups["estimate"] = estimate
        else:  # learns with the encoder's rate, in its group (as checkpoints from before aux_lr hold it)
            self.groups["encoder"] += estimate
        groups = [
            {"params": self.groups["policy"], "lr": spec.policy_lr},  # alpha_t
            {"params": self.groups["critic"], "lr": spec.critic_lr},  # beta_t
            {"params": self.groups["encoder"], "lr": spec.critic_lr},
        ]
        if "estimate" in self.groups:
            groups.append({"params": self.groups["estimate"], "lr": spec.aux_lr})
        self.optimizer = torch.optim.Adam(groups)
        self.steps = 0

    def fit_normalization(self, obs: dict[str, torch.Tensor]) -> None:
        """Standardise the vector inputs (and the auxiliary targets) with these observations' statistics."""
        obs = {key: value.to(self.device) for key, value in obs.items()}
        self.net.policy.encoder.fit_normalization(obs)
        self.target.policy.encoder.standardize.load_state_dict(self.net.policy.encoder.standardize.state_dict())
        if self.net.aux_target is not None and PRIVILEGED in obs:
            # the statistics of the frames that train the estimate (`aux_stages`), while there are any
            in_stages = self.net.policy.in_aux_stages(obs)
            rows = None if in_stages is None else in_stages[:, 0] > 0
            use_rows = rows is not None and int(rows.sum()) >= 2
            self.net.aux_target.fit(obs[PRIVILEGED][rows] if use_rows else obs[PRIVILEGED])
        if self.average is not None:  # the average starts from the standardised policy, not towards it
            self.average.load_state_dict(self.net.policy.state_dict())

    def evaluated_policy(self) -> torch.nn.Module:
        """The policy that evaluation, the kept candidates and best.pt hold: the Polyak average with
        `policy_average`, else the learner's policy (the actors explore with the latter either way)."""
        return self.net.policy if self.average is None else self.average

    def _augment(self, obs: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        pad = self.spec.depth_shift
        if pad <= 0:
            return obs
        images = set(self.net.policy.encoder.images)
        return {key: random_shift(value, pad) if key in images else value for key, value in obs.items()}

    def losses(self, batch: dict[str, Any], weights: torch.Tensor) -> dict[str, torch.Tensor]:
        """Critic and actor losses of Algorithm 1 lines 7-8 on a sampled batch (line 6)."""
        obs, next_obs, action = self._augment(batch["obs"]), self._augment(batch["next_obs"]), batch["action"]
        reward, discount = batch["reward"], batch["discount"]  # sum_n gamma^n r_{i+n}; gamma^N or 0

        # Line 7: Y_i = sum_n gamma^n r_{i+n} + gamma^N Z_w'(s_{i+N}, pi_theta'(s_{i+N})), projected on the atoms.
        critic2, target_critic2 = self.net.critic2, self.target.critic2  # twin critics, or None
        with torch.no_grad():
            next_features = self.target.policy.features(next_obs)[0]
            next_action = self.target.policy.head(next_features)
            if self.spec.target_noise > 0:  # target policy smoothing (TD3)
                clip = self.spec.target_noise_clip
                noise = (torch.randn_like(next_action) * self.spec.target_noise).clamp(-clip, clip)
                next_action = (next_action + noise).clamp(-1.0, 1.0)
            next_features = self.critic_features(next_features, next_obs)
            next_probs = F.softmax(self.target.critic(next_features, next_action), dim=1)
            # clipped double Q (TD3): per transition, the distribution with the lower mean
            if target_critic2 is not None:
                other = F.softmax(target_critic2(next_features, next_action), dim=1)
                lower = (other * self.atoms).sum(dim=1) < (next_probs * self.atoms).sum(dim=1)
                next_probs = torch.where(lower[:, None], other, next_probs)
            target_probs = categorical_projection(next_probs, reward, discount, self.atoms)

        # Line 8, delta_w: critic loss d(Y_i, Z_w(s_i, a_i)) = cross-entropy, weighted by (R p_i)^-1
        # (the importance weights; all 1 for uniform replay).
        features, estimate = self.net.policy.features(obs)
        seen = self.critic_features(features, obs)
        log_probs = F.log_softmax(self.net.critic(seen, action), dim=1)
        critic_loss = (weights * -(target_probs * log_probs).sum(dim=1)).mean()
        if critic2 is not None:
            log_probs2 = F.log_softmax(critic2(seen, action), dim=1)
            critic_loss = critic_loss + (weights * -(target_probs * log_probs2).sum(dim=1)).mean()

        # Line 8, delta_theta: maximise E[Z_w(s_i, a)] at a = pi_theta(s_i); the critic is held fixed.
        policy_action = self.net.policy.head(features)
        for critic in self.critics():
            critic.requires_grad_(False)
        q_policy = self.expected_q(seen.detach(), policy_action)
        for critic in self.critics():
            critic.requires_grad_(True)
        if self.spec.residual_alpha is None:
            actor_loss = -q_policy.mean()
        else:  # TD3+BC with the zero residual (the default FSM) as the demonstration
            # lambda = alpha / mean|Q| (TD3+BC); a batch whose Q is ~0 must not make lambda explode
            floor = 0.01 * float(self.atoms[-1] - self.atoms[0])
            q_size = q_policy.abs().mean().detach().clamp(min=floor)
            if self.stage_alpha is None:
                actor_loss = -(self.spec.residual_alpha / q_size) * q_policy.mean()
            else:  # each frame's stage's alpha (`residual_alpha_stages`; a frame without a stage: residual_alpha)
                alpha = self.spec.residual_alpha + obs["stage"] @ (self.stage_alpha - self.spec.residual_alpha)
                actor_loss = -(alpha / q_size * q_policy).mean()
            actor_loss = actor_loss + policy_action.pow(2).mean()

        # Auxiliary: the encoder's features must tell where the props are (paper Table 1).
        aux_loss, aux_error = torch.zeros((), device=self.device), None
        aux_target = self.net.aux_target  # there with the estimate (aux_size > 0)
        if estimate is not None and aux_target is not None and PRIVILEGED in obs:
            target = aux_target(obs[PRIVILEGED])
            in_stages = self.net.policy.in_aux_stages(obs)  # `aux_stages`: only their frames train it
            if in_stages is None:
                aux_loss = F.mse_loss(estimate, target)
                aux_error = ((estimate - target) * aux_target.std).detach()  # in the targets' units
            else:
                rows = in_stages[:, 0] > 0
                squared = (estimate - target).pow(2).mean(dim=1)
                aux_loss = (squared * in_stages[:, 0]).sum() / in_stages.sum().clamp(min=1.0)
                if bool(rows.any()):  # the RMS error of a batch without such frames is not defined
                    aux_error = ((estimate - target)[rows] * aux_target.std).detach()

        with torch.no_grad():
            q_taken = (log_probs.exp() * self.atoms).sum(dim=1)
            td_error = (target_probs * self.atoms).sum(dim=1) - q_taken  # for `td` priorities
        return {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "aux_loss": aux_loss,
            "aux_error": aux_error,
            "q_taken": q_taken,
            "td_error": td_error,
            "q_policy": q_policy.detach(),
            "policy_action": policy_action.detach(),
            "features": seen.detach(),
        }

    def critic_features(self, features: torch.Tensor, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """What the critic reads: the policy's features, or with `asymmetric_critic` the encoder's
        features next to the true privileged state in place of the policy's estimate of it."""
        if not self.spec.asymmetric_critic or PRIVILEGED not in obs or self.net.aux_target is None:
            return features
        encoded = features[:, : features.shape[1] - self.net.policy.aux_size]
        return torch.cat([encoded, self.net.aux_target(obs[PRIVILEGED])], dim=1)

    def critics(self) -> list[Critic]:
        """The online critic, and its twin with `twin_critic`."""
        return [self.net.critic] + ([self.net.critic2] if self.net.critic2 is not None else [])

    def expected_q(self, seen: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """E[Z_w(s, a)] per row, the mean of the critic's distribution over the atoms; with twin
        critics the lower of the two (the pessimistic one, as the actor is trained on)."""
        means = [(F.softmax(critic(seen, action), dim=1) * self.atoms).sum(dim=1) for critic in self.critics()]
        return torch.stack(means).min(dim=0).values

    def actor_moves(self) -> bool:
        """False during the critic's burn-in (`actor_delay` learner steps)."""
        return self.steps >= self.spec.actor_delay

    def update(self, batch: dict[str, Any], weights: torch.Tensor) -> tuple[dict[str, float], np.ndarray]:
        """One learner step (lines 7-10) on a batch of `to_tensors(..., self.device)`. Returns metrics
        and the TD errors of the batch (on the CPU)."""
        losses = self.losses(batch, weights.to(self.device))

        # Line 9: theta <- theta + alpha_t delta_theta, w <- w + beta_t delta_w (Adam); one backward pass.
        self.optimizer.zero_grad(set_to_none=True)
        loss = losses["critic_loss"] + self.spec.aux_weight * losses["aux_loss"]
        if self.actor_moves():
            loss = loss + losses["actor_loss"]
        loss.backward()
        if self.spec.grad_clip is not None:
            for params in self.groups.values():
                torch.nn.utils.clip_grad_norm_(params, self.spec.grad_clip)
        self.optimizer.step()

        # Line 10: target networks, soft (Polyak, tau) every step or a hard copy every t_target steps.
        self.steps += 1
        online: list[torch.Tensor] = list(self.net.parameters())
        target: list[torch.Tensor] = list(self.target.parameters())
        with torch.no_grad():
            if self.spec.target_update == "soft":
                torch._foreach_lerp_(target, online, self.spec.tau)
            elif self.steps % self.spec.target_period == 0:
                torch._foreach_copy_(target, online)
            if self.average is not None and self.spec.policy_average is not None:
                rate = 1.0 - self.spec.policy_average
                torch._foreach_lerp_(list(self.average.parameters()), list(self.net.policy.parameters()), rate)

        metrics = {
            "critic_loss": losses["critic_loss"].item(),
            "actor_loss": losses["actor_loss"].item(),
            "q_mean": losses["q_taken"].mean().item(),
        }
        if self.net.aux_target is not None:
            metrics["aux_loss"] = losses["aux_loss"].item()  # MSE in standard deviations of the targets
        self._last = losses
        return metrics, losses["td_error"].cpu().numpy()

    @torch.no_grad()
    def diagnostics(self, stage: torch.Tensor | None = None) -> dict[str, Any]:
        """What the last update saw: the residual's size (mean |a|, the fraction of components with
        |a| > 0.95), per stage when `stage` (the batch's one-hot) is given; the critic's view of the
        policy against the zero action (the default FSM): Q(s, pi(s)) - Q(s, 0); the mean |TD error|."""
        losses = self._last
        action = losses["policy_action"]
        zero = torch.zeros_like(action)
        q_zero = self.expected_q(losses["features"], zero)  # as q_policy: the lower twin
        out: dict[str, Any] = {
            "residual_abs": action.abs().mean().item(),
            "residual_saturated": (action.abs() > 0.95).float().mean().item(),
            "q_gain_over_zero": (losses["q_policy"] - q_zero).mean().item(),
            "td_abs": losses["td_error"].abs().mean().item(),
        }
        if losses.get("aux_error") is not None:  # RMS error of each privileged value (m, rad, ...)
            out["aux_rmse"] = [round(v, 4) for v in losses["aux_error"].pow(2).mean(dim=0).sqrt().tolist()]
        if stage is not None and stage.numel():
            per_stage = {}
            index = stage.argmax(dim=1)
            for s in torch.unique(index[stage.sum(dim=1) > 0]).tolist():
                rows = action[index == s]
                per_stage[int(s)] = [
                    round(rows.abs().mean().item(), 4),
                    round((rows.abs() > 0.95).float().mean().item(), 4),
                ]
            out["residual_by_stage"] = per_stage
        return out

    # -- checkpoints ------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        state = {
            "net": self.net.state_dict(),
            "target": self.target.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "steps": self.steps,
        }
        if self.average is not None:
            state["average"] = self.average.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        self.target.load_state_dict(state["target"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.steps = int(state["steps"])
        if self.average is not None:  # a checkpoint from before the average was kept: it starts here
            self.average.load_state_dict(state.get("average", self.net.policy.state_dict()))
