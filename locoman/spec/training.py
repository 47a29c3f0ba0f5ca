"""The `training:` section of a task file: D4PG hyperparameters, replay priorities, mid-way init.

Loaded by `locoman validate`, so this module imports only pydantic and the standard library (no
torch). Defaults are DeepMind Acme's D4PG defaults (DESIGN.md §6) except where the measurements in
DESIGN.md §6 argue otherwise; each such field says why in its description.

`apply_overrides(spec, ["replay.priority=td", ...])` applies the CLI's `--config key=value`
overrides (dotted keys, YAML scalar values) and validates the result with the same model.
"""

from __future__ import annotations

import difflib
import math
import re
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from locoman.spec.base import Distribution
from locoman.spec.source import YamlProblem, printable, read_value

_FINITE = ConfigDict(extra="forbid", allow_inf_nan=False)


class FsmPrioritySpec(BaseModel):
    """The paper's eq. 6: p(l) = p_final if l == 0 else base + scale * exp(rate * l)."""

    model_config = _FINITE

    p_final: float = Field(1.0, gt=0, description="Priority of a transition that ends in the final stage (l = 0).")
    base: float = Field(0.3, ge=0, description="Constant term of the priority for l > 0.")
    scale: float = Field(2.0, ge=0, description="Factor of the exponential term for l > 0.")
    rate: float = Field(
        -1.0,
        ge=-10,
        le=10,
        description=(
            "Exponent factor: p = base + scale * exp(rate * l). The paper's extracted text lost the sign; "
            "-1 (priority falls with the distance to the goal) matches the paper's argument that transitions "
            "near the end goal are learned from more often; +1 reproduces the other reading."
        ),
    )

    def priority(self, distance_to_goal: float) -> float:
        """Eq. 6 for one transition whose end stage is `distance_to_goal` stages from the final one."""
        if distance_to_goal <= 0:
            return self.p_final
        return self.base + self.scale * math.exp(self.rate * distance_to_goal)

    @model_validator(mode="after")
    def _positive_for_all_l(self) -> FsmPrioritySpec:
        if self.base <= 0 and self.scale <= 0:
            raise ValueError("fsm priority would be 0 for every l > 0: set base > 0 or scale > 0")
        return self


class ReplaySpec(BaseModel):
    """The replay table: capacity and how transitions are sampled."""

    model_config = _FINITE

    priority: Literal["uniform", "td", "fsm"] = Field(
        "uniform",
        description=(
            "How transitions are sampled: 'uniform' (Acme's D4PG), 'td' (proportional prioritised replay, "
            "Schaul et al.: |TD error|^alpha, new items at the max priority, importance weights), "
            "'fsm' (the paper's eq. 6 from info['distance_to_goal'], its method 1)."
        ),
    )
    size: int = Field(
        1_000_000,
        ge=1,
        le=100_000_000,
        description="Capacity in n-step transitions (oldest dropped first). A 64x64 depth transition takes ~33 kB.",
    )
    alpha: float = Field(0.6, ge=0, le=1, description="'td' only: priority exponent (p = |delta|^alpha).")
    beta0: float = Field(
        0.4,
        ge=0,
        le=1,
        description="'td' and 'fsm': initial importance-sampling exponent (Algorithm 1 line 8 with beta = 1).",
    )
    beta_steps: int = Field(
        100_000, ge=1, description="Learner steps over which beta is annealed linearly from beta0 to 1."
    )
    importance_weights: bool = Field(
        True,
        description="Weight the critic loss by (N * P(i))^-beta / max (Algorithm 1 line 8); ignored for 'uniform'.",
    )
    td_epsilon: float = Field(1e-6, gt=0, le=1, description="'td' only: added to |delta| so no item gets priority 0.")
    fsm: FsmPrioritySpec = Field(default_factory=FsmPrioritySpec, description="Parameters of the paper's eq. 6.")


class MidwayInitSpec(BaseModel):
    """Paper §4.2: the probability that an episode starts at a recorded stable mid-way stage."""

    model_config = _FINITE

    p0: float = Field(0.5, ge=0, le=1, description="Probability at learner step 0.")
    decay_steps: int = Field(2000, ge=1, description="Learner steps over which it decays linearly from p0 to p_min.")
    p_min: float = Field(0.0, ge=0, le=1, description="Probability after decay_steps learner steps.")

    def probability(self, learner_step: int) -> float:
        fraction = min(1.0, max(0, learner_step) / self.decay_steps)
        return self.p0 + (self.p_min - self.p0) * fraction

    @model_validator(mode="after")
    def _decays(self) -> MidwayInitSpec:
        if self.p_min > self.p0:
            raise ValueError(f"p_min ({self.p_min}) must not exceed p0 ({self.p0})")
        return self


class FocusCase(BaseModel):
    """One case of `focus`: a share of the episodes, and the sub-ranges they draw from."""

    model_config = _FINITE

    probability: float = Field(
        0.0, ge=0, le=1, description="Share of the actors' whole episodes drawn with these focus ranges. 0: off."
    )
    randomize: dict[str, Distribution] = Field(
        default_factory=dict,
        description=(
            "dotted parameter path -> its focus range, as in the task's `randomize:` (same kind, offset or "
            "uniform, and inside the task's range)."
        ),
    )

    @model_validator(mode="after")
    def _ranges_to_draw(self) -> FocusCase:
        if self.probability > 0 and not self.randomize:
            raise ValueError("focus.probability > 0 needs focus.randomize: the ranges to draw those episodes from")
        return self


class FocusSpec(FocusCase):
    """Exploration episodes that draw some randomised parameters from a sub-range of the task's.

    A rare hard case (a narrow box, 15 % of the task's boxes) gives the critic few transitions to learn
    it from. With `probability` > 0 an actor starts that share of its whole episodes (not the mid-way
    starts) with the parameters listed in `randomize` drawn from these ranges instead of the task's;
    every other parameter, and every evaluation, selection and `locoman run`, keeps the task's own
    randomisation. The ranges must lie inside the task's (`locoman validate` checks them), so the
    focus changes how often a case is trained on, never what is evaluated. More than one case (both
    ends of a range, say) go in `cases`, each with its own probability; one draw per episode picks
    at most one of them.
    """

    cases: list[FocusCase] = Field(
        default_factory=list,
        description="Further focus cases, each {probability, randomize}; all the probabilities sum to at most 1.",
    )

    @model_validator(mode="after")
    def _at_most_every_episode(self) -> FocusSpec:
        total = sum(case.probability for _, case in self.active())
        if total > 1 + 1e-9:
            raise ValueError(f"the focus probabilities sum to {total:g}; a share of the episodes is at most 1")
        return self

    def active(self) -> list[tuple[tuple[str | int, ...], FocusCase]]:
        """(where in `focus`, the case) for each case that is on (probability > 0), in draw order."""
        cases: list[tuple[tuple[str | int, ...], FocusCase]] = [((), self)]
        cases += [(("cases", index), case) for index, case in enumerate(self.cases)]
        return [(where, case) for where, case in cases if case.probability > 0]


class SelectionSpec(BaseModel):
    """Which policy a run ships as best.pt: the evaluation that scored highest, or a re-evaluation of the top few.

    A 10-episode evaluation is noisy (a 90 % policy scores 70-100 %), and the highest of thirty such
    scores is mostly luck. With `candidates` > 0 the policies of the `candidates` highest evaluation
    returns are kept, and at the end of the run each is evaluated again on `episodes` episodes of
    seeds that neither exploration nor the evaluations use (seed + 2 * 10^6, ...); best.pt becomes the
    one with the highest success rate there (then the highest mean return). With `ensemble` > 0
    best.pt is instead the `ensemble` highest of them together: their deterministic actions
    averaged (each network with its own observation statistics), itself evaluated on the same seeds.
    """

    model_config = _FINITE

    candidates: int = Field(
        0,
        ge=0,
        le=100,
        description=(
            "Policies (those of the highest evaluation returns) re-evaluated at the end of the run. "
            "0: best.pt is the policy of the highest evaluation return."
        ),
    )
    episodes: int = Field(30, ge=1, le=10000, description="Episodes of each candidate's re-evaluation.")
    ensemble: int = Field(
        0,
        ge=0,
        le=100,
        description=(
            "best.pt averages the actions of this many of the candidates, the highest on the "
            "re-evaluation (0: the highest alone). At most `candidates`."
        ),
    )

    @model_validator(mode="after")
    def _ensemble_of_candidates(self) -> SelectionSpec:
        if self.ensemble > self.candidates:
            raise ValueError(
                f"selection.ensemble {self.ensemble} is more than selection.candidates {self.candidates}: "
                "the ensemble is made of the re-evaluated candidates"
            )
        return self


class NetworkSpec(BaseModel):
    """Layer sizes. Dict observations with a depth image use the paper's Fig. 4 encoder."""

    model_config = _FINITE

    policy_layers: list[int] = Field(
        [256, 256, 256], min_length=1, description="Actor MLP hidden sizes for vector observations (Acme's D4PG)."
    )
    critic_layers: list[int] = Field(
        [512, 512, 256], min_length=1, description="Critic MLP hidden sizes for vector observations (Acme's D4PG)."
    )
    visual_layers: list[int] = Field(
        [512, 512, 256], min_length=1, description="Actor and critic MLP hidden sizes after the Fig. 4 depth encoder."
    )
    conv_filters: int = Field(32, ge=1, le=1024, description="Fig. 4: filters of the depth convolution.")
    conv_kernel: int = Field(8, ge=1, le=64, description="Fig. 4: kernel size of the depth convolution.")
    conv_stride: int = Field(
        1,
        ge=1,
        le=16,
        description=(
            "Stride of the depth convolution. 1 with a 2x2 max-pool gives the paper's ~1.6 M encoder parameters "
            "(DESIGN.md §6); 4 gives 0.1 M and a ~10x faster learner step on CPU."
        ),
    )
    pool: int = Field(2, ge=1, le=16, description="Fig. 4: max-pool size after the convolution.")
    latent: int = Field(64, ge=1, le=4096, description="Fig. 4: units of the depth latent vector.")
    normalize: bool = Field(
        True,
        description=(
            "Standardise every vector observation except the stage one-hot with the mean and std of the replay when "
            "learning starts (kept in the policy, so a loaded policy applies them). Foot forces are hundreds of "
            "newtons while every other proprioceptive value stays below ~3."
        ),
    )
    layer_norm: bool = Field(
        True,
        description=(
            "First MLP layer as Linear-LayerNorm-tanh (Acme's LayerNormMLP); it keeps the depth latent, proprioception, "
            "one-hot and action inputs on one scale. The policy's last layer always starts near zero (DDPG init)."
        ),
    )

    estimator: Literal["shared", "separate"] = Field(
        "shared",
        description=(
            "Where the state estimate of `aux_weight` comes from: 'shared', a head on the encoder that the critic's "
            "loss also trains; 'separate', its own depth encoder (the Fig. 4 sizes with a LayerNorm-tanh latent, depth "
            "images only) that only the auxiliary loss trains, so the critic's gradients cannot trade the estimate's "
            "accuracy away."
        ),
    )

    @model_validator(mode="after")
    def _positive_layers(self) -> NetworkSpec:
        for name in ("policy_layers", "critic_layers", "visual_layers"):
            if any(size < 1 for size in getattr(self, name)):
                raise ValueError(f"{name}: every layer needs at least 1 unit")
        return self


#: The learner devices `training.device` accepts (torch's names).
DEVICE_PATTERN = r"cpu|cuda(:[0-9]+)?"
_Std = Annotated[float, Field(ge=0, le=10)]


class TrainingSpec(BaseModel):
    """D4PG settings: the `training:` section of a task file, overridable with `--config key=value`."""

    model_config = _FINITE

    algorithm: Literal["d4pg"] = Field("d4pg", description="The learning algorithm (built-in D4PG).")
    steps: int | None = Field(
        None,
        ge=1,
        description=(
            "Environment steps (stages, for a task file) of a `locoman train` run; --steps overrides it. "
            "null: 100 000. Size it for the task: a task transition is a whole stage of physics."
        ),
    )
    seed: int = Field(0, ge=0, description="Seed of networks, exploration and environments.")
    device: str = Field(
        "cpu",
        pattern=f"^({DEVICE_PATTERN})$",
        description=(
            "Where the learner's networks, target networks and batches live: cpu, cuda or cuda:N (a torch device). "
            "Actors and evaluation always act on the CPU with a copy of the policy (docs/scaling.md)."
        ),
    )

    @field_validator("sigma", mode="before")
    @classmethod
    def _one_std_or_one_per_index(cls, value: Any) -> Any:
        """One message for a bad `sigma`, instead of one per branch of its union."""
        values = value if isinstance(value, list) else [value]
        if not values:
            raise ValueError("the list is empty: give one std per action index, or one number for all")
        for item in values:
            if isinstance(item, bool) or not isinstance(item, int | float):
                raise ValueError(f"expected a number or a list of numbers (one per action index), got {item!r}")
            if not 0 <= item <= 10:
                raise ValueError(f"each std must lie in [0, 10], got {item}")
        return value

    @field_validator("device", mode="before")
    @classmethod
    def _torch_device(cls, value: object) -> object:
        if isinstance(value, str) and not re.fullmatch(DEVICE_PATTERN, value):
            raise ValueError(f"{value!r} is not a device the learner can use: cpu, cuda or cuda:N")
        return value

    discount: float = Field(0.99, gt=0, le=1, description="Discount gamma per environment (stage) step.")
    n_step: int = Field(5, ge=1, le=100, description="N of the N-step return (Algorithm 1 line 7).")
    batch_size: int = Field(256, ge=1, le=65536, description="Transitions per learner step (M).")
    policy_lr: float = Field(
        3e-4,
        gt=0,
        le=1,
        description="Adam learning rate of the actor. Acme: 1e-4; 3e-4 learned faster on Pendulum (DESIGN.md §6).",
    )
    critic_lr: float = Field(
        3e-4,
        gt=0,
        le=1,
        description="Adam learning rate of the critic and the shared depth encoder. Acme: 1e-4; 3e-4 measured faster.",
    )
    grad_clip: float | None = Field(
        40.0, gt=0, description="Clip each loss's gradient norm (Acme clips at 40); null: no clipping."
    )
    atoms: int = Field(51, ge=2, le=1001, description="Atoms of the categorical critic's support.")
    v_min: float | None = Field(
        None,
        description=(
            "Lowest atom. null: derived from reward_bounds; else, for a task file, from the bounds of its reward "
            "terms (locoman.spec.rewards.return_bounds); else Acme's -150."
        ),
    )
    v_max: float | None = Field(None, description="Highest atom. null: derived from reward_bounds, else Acme's 150.")
    reward_bounds: tuple[float, float] | None = Field(
        None,
        description=(
            "[r_min, r_max] of one step's reward (before reward_scale). When set and v_min/v_max are null, the support "
            "is [min(0, r_min), max(0, r_max)] * reward_scale / (1 - discount), the range of any discounted return."
        ),
    )
    reward_scale: float = Field(
        1.0,
        gt=0,
        description="Rewards are multiplied by this before learning (Pendulum learned with 0.1, DESIGN.md §6).",
    )
    sigma: _Std | Annotated[list[_Std], Field(min_length=1)] = Field(
        0.3,
        description=(
            "Std of the Gaussian exploration noise on the [-1, 1] action (Acme). A list gives one std per action "
            "index (action_size values), e.g. more exploration on the one index that a stage's hard correction uses."
        ),
    )
    twin_critic: bool = Field(
        False,
        description=(
            "Clipped double Q (TD3, Fujimoto et al. 2018) for the categorical critic: two critics on the shared "
            "features; the target takes, per transition, the next-state distribution with the lower mean, and the "
            "actor maximises the lower of the two Q values. Against a critic's errors, which an actor exploits when "
            "data is scarce."
        ),
    )
    target_noise: float = Field(
        0.0,
        ge=0,
        le=1,
        description=(
            "Target policy smoothing (TD3, Fujimoto et al. 2018): the std of the Gaussian noise added to the target "
            "policy's action in the critic's target, so the critic cannot rate one action far above its neighbours "
            "(a narrow peak the actor would climb). In [-1, 1] action units; TD3 uses 0.2. 0: off."
        ),
    )
    target_noise_clip: float = Field(
        0.5, gt=0, le=2, description="The bound on each component of the target policy's noise (TD3: 0.5)."
    )
    actor_delay: int = Field(
        0,
        ge=0,
        description=(
            "Learner steps during which only the critic (and the encoder) learn and the policy stays as initialised "
            "(a near-zero residual: the default FSM). Residual policy learning's critic burn-in (Silver et al. 2018)."
        ),
    )
    residual_alpha: float | None = Field(
        None,
        gt=0,
        description=(
            "Behaviour-regularised actor (TD3+BC, Fujimoto & Gu 2021, with the zero residual - the default FSM - as "
            "the demonstration): actor loss = -alpha * Q / mean|Q| + mean(a^2). Keeps the adjustment near zero "
            "unless the critic is sure it pays. null: the plain DPG loss -Q."
        ),
    )
    residual_alpha_stages: dict[str, Annotated[float, Field(gt=0, allow_inf_nan=False)]] = Field(
        {},
        description=(
            "residual_alpha for the frames of these stages, by stage name (the others take residual_alpha): a "
            "weaker pull towards the zero residual (a larger alpha) where the correction decides the episode, "
            "say the grasp stages, without loosening it in the stages where the default FSM is right. Needs "
            "residual_alpha and the stage one-hot (observation.stage_onehot)."
        ),
    )
    aux_weight: float = Field(
        0.0,
        ge=0,
        description=(
            "Weight of an auxiliary loss on the shared encoder: regress the environment's info['privileged'] (a task "
            "environment's props in the robot frame: the box pose and size, the door handle) from the observation "
            "features, as the paper's depth network estimates the box pose (its Table 1). Training only: the policy "
            "still acts from its observation alone. 0: off (and for environments without info['privileged'])."
        ),
    )
    aux_stages: list[str] = Field(
        [],
        description=(
            "The stages whose frames train the state estimate (`aux_weight`); in every other stage the policy and the "
            "critic read zeros in its place. [] (default): every stage. E.g. the stages before and during a grasp, "
            "where the box is in view and its size decides the action, rather than the carry, where it is held."
        ),
    )
    aux_lr: float | None = Field(
        None,
        gt=0,
        le=1,
        description=(
            "Adam learning rate of the state estimate: the estimator head and, with network.estimator 'separate', "
            "its encoder (a shared encoder keeps critic_lr). null: critic_lr."
        ),
    )
    asymmetric_critic: bool = Field(
        False,
        description=(
            "Asymmetric actor-critic (Pinto et al. 2018): the critic reads the true privileged state (info['privileged'], "
            "standardised) where the policy reads its estimate from depth, so the value is learned from the state "
            "itself while the policy still acts from its observation alone. Training only; needs aux_weight > 0."
        ),
    )
    depth_shift: int = Field(
        0,
        ge=0,
        le=16,
        description=(
            "Random-shift augmentation of depth images in learner batches (DrQ, Kostrikov et al. 2020): pad by this "
            "many pixels (edge values) and crop back at a random offset, independently for obs and next_obs. 0: off."
        ),
    )
    target_update: Literal["soft", "hard"] = Field(
        "soft",
        description=(
            "'soft': Polyak averaging with tau every step; 'hard': copy every target_period steps (Acme). "
            "Soft tau 0.005 learned faster on Pendulum (DESIGN.md §6)."
        ),
    )
    tau: float = Field(0.005, gt=0, le=1, description="Soft target update rate (target_update: soft).")
    policy_average: float | None = Field(
        None,
        gt=0,
        lt=1,
        description=(
            "Evaluate, keep and ship a Polyak-averaged copy of the policy (Polyak & Juditsky 1992: an exponential "
            "moving average of its weights, theta_avg <- policy_average * theta_avg + (1 - policy_average) * theta "
            "every learner step; 0.999 averages over ~1000 steps) in place of the learner's own, whose quality swings "
            "from one evaluation to the next. The actors still explore with the learner's policy. null: evaluate "
            "the learner's policy."
        ),
    )
    target_period: int = Field(100, ge=1, description="Learner steps between hard target copies (target_update: hard).")
    min_replay: int = Field(1000, ge=1, description="Transitions in replay before the learner starts (Acme).")
    samples_per_insert: float = Field(
        256.0,
        gt=0,
        le=1e6,
        description=(
            "Sampled transitions per inserted transition, enforced by a rate limiter so results do not depend on "
            "machine speed. 256 = one learner step per environment step at batch 256, the setting measured on "
            "Pendulum in DESIGN.md §6 (Acme: 32)."
        ),
    )
    actors: int | None = Field(
        None,
        ge=0,
        le=512,
        description="Actor processes (K). null: the number of CPU cores. 0: one actor inside the learner process (reproducible).",
    )
    actor_update_period: int = Field(
        100, ge=1, description="t_actors: learner steps between pushes of the policy weights to the actors."
    )
    eval_period: int = Field(
        30, ge=1, description="Learner steps between evaluations of the deterministic policy (paper: 30)."
    )
    eval_episodes: int = Field(5, ge=1, le=10000, description="Episodes per evaluation.")
    eval_process: bool = Field(
        True,
        description=(
            "With actor processes: evaluate in a process of its own (Acme's evaluator) that takes the newest pushed "
            "weights once eval_period learner steps have passed, so evaluation never pauses the actors or the learner; "
            "an evaluation still running when the next is due is not queued. false: evaluate inside the learner."
        ),
    )
    checkpoint_period: int = Field(
        1000, ge=1, description="Learner steps between checkpoints (also written at the end)."
    )
    checkpoint_replay: bool = Field(
        True,
        description="Save the replay table with each checkpoint so --resume continues learning from the same data.",
    )
    log_period: int = Field(
        100, ge=1, description="Learner steps between loss records in metrics.jsonl and TensorBoard."
    )
    replay: ReplaySpec = Field(default_factory=ReplaySpec, description="Replay capacity and priority mode.")
    selection: SelectionSpec = Field(
        default_factory=SelectionSpec,
        description="Choosing best.pt at the end of the run: re-evaluate the top candidates.",
    )
    midway_init: MidwayInitSpec = Field(
        default_factory=MidwayInitSpec, description="Mid-way initialisation schedule (§4.2)."
    )
    focus: FocusSpec = Field(
        default_factory=FocusSpec,
        description="Exploration episodes drawn from sub-ranges of the task's randomisation (rare hard cases).",
    )
    network: NetworkSpec = Field(default_factory=NetworkSpec, description="Network sizes (vector MLP and Fig. 4).")

    @model_validator(mode="after")
    def _consistent(self) -> TrainingSpec:
        if self.reward_bounds is not None and self.reward_bounds[0] > self.reward_bounds[1]:
            raise ValueError(f"reward_bounds {list(self.reward_bounds)}: r_min must not exceed r_max")
        if (self.v_min is None) != (self.v_max is None):
            raise ValueError("set both v_min and v_max, or neither")
        low, high = self.support()
        if not low < high:
            raise ValueError(f"the critic support needs v_min < v_max, got [{low}, {high}]")
        if self.asymmetric_critic and self.aux_weight <= 0:
            raise ValueError(
                "asymmetric_critic needs aux_weight > 0 (the policy's estimate of the state the critic reads)"
            )
        if self.aux_weight <= 0 and (self.aux_stages or self.network.estimator != "shared" or self.aux_lr):
            setting = "aux_stages" if self.aux_stages else "aux_lr" if self.aux_lr else "network.estimator"
            raise ValueError(f"{setting} needs aux_weight > 0 (it shapes the state estimate of the auxiliary loss)")
        if self.residual_alpha_stages and self.residual_alpha is None:
            raise ValueError("residual_alpha_stages needs residual_alpha (the alpha of every other stage)")
        if len(set(self.aux_stages)) != len(self.aux_stages):
            raise ValueError(f"aux_stages {self.aux_stages}: a stage is named twice")
        if self.reward_bounds is not None and self.v_min is None and self.discount >= 1:
            raise ValueError("deriving the support from reward_bounds needs discount < 1; set v_min and v_max")
        return self

    def support(self) -> tuple[float, float]:
        """[v_min, v_max] of the categorical critic."""
        if self.v_min is not None and self.v_max is not None:
            return self.v_min, self.v_max
        if self.reward_bounds is not None and self.discount < 1:
            horizon = self.reward_scale / (1.0 - self.discount)
            low, high = min(0.0, self.reward_bounds[0]) * horizon, max(0.0, self.reward_bounds[1]) * horizon
            if low == high:
                high = low + 1.0
            return low, high
        return -150.0, 150.0


class TrainingConfigError(ValueError):
    """A `--config` override or a `training:` section that does not validate; the message is one line."""


def dotted_keys(model: type[BaseModel] = TrainingSpec, prefix: str = "") -> list[str]:
    """Every settable dotted key of `model` (nested models expanded), for did-you-mean messages."""
    keys = []
    for name, field in model.model_fields.items():
        annotation = field.annotation
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            keys.extend(dotted_keys(annotation, f"{prefix}{name}."))
        else:
            keys.append(f"{prefix}{name}")
    return keys


def _parse_value(key: str, text: str) -> Any:
    """A `--config` value, read as a task file reads values (YAML 1.2 numbers: `3e-4`, not `1:30`)."""
    try:
        return read_value(text)
    except YamlProblem as problem:
        raise TrainingConfigError(f"--config {printable(key)}={printable(text)}: {problem.message}") from None


def apply_overrides(spec: TrainingSpec, overrides: list[str]) -> TrainingSpec:
    """`spec` with `key=value` overrides applied (dotted keys, YAML values), validated again."""
    data = spec.model_dump()
    known = dotted_keys()
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise TrainingConfigError(f"--config {printable(item)!r}: expected key=value (e.g. replay.priority=td)")
        if key not in known:
            close = difflib.get_close_matches(key, known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else f"; known keys: {', '.join(known)}"
            raise TrainingConfigError(f"--config: unknown key '{printable(key)}'{hint}")
        node = data
        *parents, leaf = key.split(".")
        for part in parents:
            node = node[part]
        node[leaf] = _parse_value(key, raw)
    return validate_training(data)


def validate_training(data: Any) -> TrainingSpec:
    """TrainingSpec.model_validate with the first error as one line (`key: message`)."""
    try:
        return TrainingSpec.model_validate(data)
    except ValidationError as error:
        from locoman.spec.check import plain_message  # the checker imports this module

        first = error.errors(include_url=False)[0]
        where = ".".join(str(part) for part in first["loc"]) or "training"
        more = f" (and {error.error_count() - 1} more)" if error.error_count() > 1 else ""
        raise TrainingConfigError(f"{where}: {plain_message(first)}{more}") from None
