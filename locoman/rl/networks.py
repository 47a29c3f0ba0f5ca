"""Actor and critic networks: an MLP for vector observations, the paper's Fig. 4 for depth images.

Observations are always dicts of arrays inside locoman.rl (a Box observation is `{"obs": x}`), and
the `ObservationLayout` (key -> shape) says how to build the networks. A key whose shape has two
or three dimensions is an image (H, W) or (C, H, W) and goes through the depth encoder; all other
keys are flattened and concatenated in key order (e.g. proprio (47,), stage one-hot (n,)).

The depth encoder belongs to the policy module, and the critic reads the same encoder's features,
so both losses train it (Algorithm 1 line 1, paper §3.3).

Output: tanh, so the action is in [-1, 1]. The paper's Fig. 4 caption says ReLU on the last layer;
a deterministic policy needs both signs (a stage target is moved either way from its default, w = w0
+ scale * a) and a bounded range (the action mapping's `scale` is then the largest adjustment, and
the policy gradient cannot push the output past a clipping box where its gradient vanishes). ReLU is
used on every hidden layer.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import cast

import torch
from torch import nn

from locoman.spec.training import NetworkSpec

ObservationLayout = dict[str, tuple[int, ...]]


def image_keys(layout: ObservationLayout) -> list[str]:
    return [key for key in sorted(layout) if len(layout[key]) in (2, 3)]


def vector_keys(layout: ObservationLayout) -> list[str]:
    return [key for key in sorted(layout) if len(layout[key]) not in (2, 3)]


def mlp(
    sizes: list[int], out_activation: nn.Module | None = None, layer_norm: bool = True, near_zero_output: bool = False
) -> nn.Sequential:
    """Linear layers with ReLU between them.

    layer_norm: the first hidden layer is Linear -> LayerNorm -> tanh (Acme's LayerNormMLP), which
    keeps inputs of different scales (depth latent, proprioception, one-hot, action) comparable.
    near_zero_output: the last layer starts at ~0 (weights in +-3e-3, DDPG), so a tanh policy starts
    unsaturated; a saturated tanh has no gradient to come back (seen on Pendulum without it).
    """
    layers: list[nn.Module] = []
    for index, (fan_in, fan_out) in enumerate(itertools.pairwise(sizes)):
        linear = nn.Linear(fan_in, fan_out)
        layers.append(linear)
        if index < len(sizes) - 2:
            layers += [nn.LayerNorm(fan_out), nn.Tanh()] if layer_norm and index == 0 else [nn.ReLU()]
    if near_zero_output:  # the output layer: the last linear one
        nn.init.uniform_(linear.weight, -3e-3, 3e-3)
        nn.init.zeros_(linear.bias)
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


class DepthEncoder(nn.Module):
    """Fig. 4: conv (32 filters 8x8) -> ReLU -> max-pool -> flatten -> 64 units -> ReLU.

    `latent_norm`: the 64 units as LayerNorm -> tanh instead of ReLU (the separate state estimator's
    encoder: it learned the box's size faster and closer that way, docs/training.md)."""

    def __init__(self, image_shape: tuple[int, ...], spec: NetworkSpec, latent_norm: bool = False):
        super().__init__()
        channels = 1 if len(image_shape) == 2 else image_shape[0]
        self.conv = nn.Conv2d(channels, spec.conv_filters, spec.conv_kernel, stride=spec.conv_stride)
        self.pool = nn.MaxPool2d(spec.pool)
        height, width = image_shape[-2:]
        conv_h = (height - spec.conv_kernel) // spec.conv_stride + 1
        conv_w = (width - spec.conv_kernel) // spec.conv_stride + 1
        if conv_h < spec.pool or conv_w < spec.pool:
            raise ValueError(f"depth image {image_shape} is too small for kernel {spec.conv_kernel}, pool {spec.pool}")
        flat = spec.conv_filters * (conv_h // spec.pool) * (conv_w // spec.pool)
        self.fc = nn.Linear(flat, spec.latent)
        self.norm = nn.LayerNorm(spec.latent) if latent_norm else None
        self.out_features = spec.latent

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        if image.dim() == 3:  # (B, H, W): one depth channel
            image = image.unsqueeze(1)
        features = self.pool(torch.relu(self.conv(image)))
        latent = self.fc(features.flatten(1))
        return torch.relu(latent) if self.norm is None else torch.tanh(self.norm(latent))


#: Vector keys that are never standardised: the task environment's stage one-hot.
UNNORMALIZED_KEYS = ("stage",)
#: Standardised inputs are clipped to this many standard deviations.
NORMALIZED_CLIP = 5.0


class Standardizer(nn.Module):
    """(x - mean) / std, clipped to +-5, with the statistics of the replay when learning starts.

    The statistics are parameters that no optimiser moves (requires_grad False), so they travel
    with the policy's weights to the actors and inside every checkpoint; `fit` sets them. Until
    then they are 0 and 1 (the identity).
    """

    def __init__(self, size: int):
        super().__init__()
        self.mean = nn.Parameter(torch.zeros(size), requires_grad=False)
        self.std = nn.Parameter(torch.ones(size), requires_grad=False)

    @torch.no_grad()
    def fit(self, values: torch.Tensor) -> None:
        values = values.reshape(values.shape[0], -1).double()
        self.mean.copy_(values.mean(dim=0).float())
        # a constant input (a foot always in contact) keeps unit scale rather than dividing by ~0
        std = values.std(dim=0, unbiased=False).float()
        self.std.copy_(torch.where(std > 1e-6, std, torch.ones_like(std)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).clamp(-NORMALIZED_CLIP, NORMALIZED_CLIP)


class ObservationEncoder(nn.Module):
    """Dict observation -> feature vector: depth latent(s) concatenated with the flat vector terms."""

    def __init__(self, layout: ObservationLayout, spec: NetworkSpec, latent_norm: bool = False):
        super().__init__()
        self.images = image_keys(layout)
        self.vectors = vector_keys(layout)
        depth = {key: DepthEncoder(layout[key], spec, latent_norm) for key in self.images}
        self.depth = nn.ModuleDict(depth)
        self.standardize = nn.ModuleDict(
            {
                key: Standardizer(math.prod(layout[key]))
                for key in self.vectors
                if spec.normalize and key not in UNNORMALIZED_KEYS
            }
        )
        self.out_features = sum(encoder.out_features for encoder in depth.values()) + sum(
            math.prod(layout[key]) for key in self.vectors
        )

    def fit_normalization(self, obs: dict[str, torch.Tensor]) -> None:
        """Set the standardisation of the vector inputs from a batch of observations (the replay)."""
        for key, standardizer in self.standardize.items():
            cast(Standardizer, standardizer).fit(obs[key].flatten(1))  # a ModuleDict's values are Modules to mypy

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.depth[key](obs[key]) for key in self.images]
        for key in self.vectors:
            value = obs[key].flatten(1)
            parts.append(self.standardize[key](value) if key in self.standardize else value)
        return torch.cat(parts, dim=1) if len(parts) > 1 else parts[0]


class Policy(nn.Module):
    """The deterministic actor pi_theta(s) in [-1, 1]^action_dim (with the shared encoder).

    `aux_size` > 0: the policy also estimates a privileged state (the props' poses, in standard
    deviations of their training statistics) from the encoder's features, and the actor and the
    critic read that estimate next to the features (`features()`). Only the auxiliary loss trains
    the estimator: its output enters the heads detached, so it stays an estimate of the state.
    With `spec.estimator` "separate" the estimate comes from its own depth encoder (Fig. 4 sizes,
    a LayerNorm-tanh latent, depth images only), which the critic's loss never moves.

    `aux_stages` (indices into the stage one-hot; empty: every stage): the stages whose frames
    train the estimator; in every other stage the heads read zeros (the training mean) in its place.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        action_dim: int,
        spec: NetworkSpec,
        aux_size: int = 0,
        aux_stages: Sequence[int] = (),
    ):
        super().__init__()
        self.encoder = ObservationEncoder(layout, spec)
        self.aux_size = aux_size
        self.aux_stages = list(aux_stages)
        if self.aux_stages and "stage" not in layout:
            raise ValueError("aux_stages needs the stage one-hot in the observation")
        self.estimator_encoder: ObservationEncoder | None = None
        estimator_in = self.encoder.out_features
        if aux_size and spec.estimator == "separate":
            images = {key: layout[key] for key in image_keys(layout)}
            if not images:
                raise ValueError("network.estimator 'separate' needs a depth image in the observation")
            self.estimator_encoder = ObservationEncoder(images, spec, latent_norm=True)
            estimator_in = self.estimator_encoder.out_features
        self.estimator = mlp([estimator_in, 256, aux_size], layer_norm=False) if aux_size else None
        self.out_features = self.encoder.out_features + aux_size
        hidden = spec.visual_layers if self.encoder.images else spec.policy_layers
        self.head = mlp([self.out_features, *hidden, action_dim], nn.Tanh(), spec.layer_norm, near_zero_output=True)

    def estimate(self, obs: dict[str, torch.Tensor], encoded: torch.Tensor | None = None) -> torch.Tensor:
        """The privileged-state estimate of an observation batch (for the auxiliary loss); `encoded`:
        the shared encoder's features of `obs`, when the caller has them."""
        if self.estimator is None:
            raise ValueError("this policy estimates no privileged state (aux_size 0)")
        if self.estimator_encoder is not None:
            return self.estimator(self.estimator_encoder(obs))
        return self.estimator(self.encoder(obs) if encoded is None else encoded)

    def in_aux_stages(self, obs: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """(B, 1): 1 where the observation is in one of `aux_stages`, else 0; None for every stage."""
        if not self.aux_stages:
            return None
        return obs["stage"][:, self.aux_stages].sum(dim=1, keepdim=True).clamp(max=1.0)

    def features(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(what the heads read, the state estimate with its gradient) for an observation batch."""
        encoded = self.encoder(obs)
        if self.estimator is None:
            return encoded, None
        estimate = self.estimate(obs, encoded)
        read = estimate.detach()
        in_stages = self.in_aux_stages(obs)
        if in_stages is not None:
            read = read * in_stages
        return torch.cat([encoded, read], dim=1), estimate

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return self.head(self.features(obs)[0])


class PolicyEnsemble(nn.Module):
    """Several trained actors of one observation layout and action size as one: the mean of their
    actions (`selection.ensemble`). Each member standardises the observation with its own statistics.

    `estimate` is the first member's (the highest on the selection episodes): the members' estimates
    are in the units of their own training statistics, so a mean of them would mix units.
    """

    def __init__(self, members: Sequence[Policy]):
        super().__init__()
        if not members:
            raise ValueError("an ensemble needs at least one policy")
        self.members = nn.ModuleList(members)

    def estimate(self, obs: dict[str, torch.Tensor], encoded: torch.Tensor | None = None) -> torch.Tensor:
        return cast(Policy, self.members[0]).estimate(obs, encoded)

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.stack([member(obs) for member in self.members]).mean(dim=0)


class Critic(nn.Module):
    """The categorical critic Z_w(s, a): logits over the atoms, from encoder features and the action."""

    def __init__(self, features: int, action_dim: int, atoms: int, hidden: list[int], layer_norm: bool = True):
        super().__init__()
        self.head = mlp([features + action_dim, *hidden, atoms], layer_norm=layer_norm)

    def forward(self, features: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.head(torch.cat([features, action], dim=1))


class ActorCritic(nn.Module):
    """Policy (with the encoder) and critic; the critic reads the policy's encoder features.

    `aux_size` > 0: the policy's state estimator (see `Policy`) and the standardisation of its
    training targets, which only the learner needs.
    """

    def __init__(
        self,
        layout: ObservationLayout,
        action_dim: int,
        atoms: int,
        spec: NetworkSpec,
        aux_size: int = 0,
        twin: bool = False,
        aux_stages: Sequence[int] = (),
    ):
        super().__init__()
        self.policy = Policy(layout, action_dim, spec, aux_size, aux_stages)
        hidden = spec.visual_layers if self.policy.encoder.images else spec.critic_layers
        self.critic = Critic(self.policy.out_features, action_dim, atoms, hidden, spec.layer_norm)
        # twin: a second critic for clipped double Q (TD3); both read the same encoder features
        self.critic2 = Critic(self.policy.out_features, action_dim, atoms, hidden, spec.layer_norm) if twin else None
        self.aux_target = Standardizer(aux_size) if aux_size else None


def count_parameters(module: nn.Module) -> int:
    return sum(parameter.numel() for parameter in module.parameters())
