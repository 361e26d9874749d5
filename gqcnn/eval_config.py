"""The evaluation's config (:func:`gqcnn.evaluate.evaluate`): trials, images, ground truth,
policies."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

from dexgen.common.config import NON_NEGATIVE, Range
from dexgen.grasps.labels import LabelConfig
from dexgen.hardware.camera import Intrinsics
from dexgen.physics.trials import PhysicsConfig
from dexgen.scene.noise import ImageNoiseConfig
from dexgen.scene.state import StateConfig
from gqcnn.policy import PolicyConfig

GROUND_TRUTHS = ("analytic", "physics", "both")
#: First-round candidates executed per trial under a physical ground truth unless the config
#: says otherwise (``make evaluate``'s count; see EvalConfig.physics_candidates).
PHYSICS_CANDIDATES = 8


@dataclass(frozen=True)
class EvalConfig:
    """An evaluation run."""

    trials: Annotated[int, Range(ge=1, le=1_000_000)] = 100
    seed: Annotated[int, NON_NEGATIVE] = 0
    #: The planning images' noise: kind "sensor" (the structured-light camera of
    #: :mod:`dexgen.scene.sensor`: what one real depth image suffers), "none", or "dexnet"
    #: (Dex-Net's training augmentation, whose whole-image depth scale of +/- 3 % leaves no
    #: successful candidate in about half of the trials).
    noise: ImageNoiseConfig = field(default_factory=ImageNoiseConfig)
    state: StateConfig = field(default_factory=StateConfig)
    #: The ground truth; None takes the label config of the model's training dataset.
    labels: LabelConfig | None = None
    #: Robust-epsilon samples of the ground truth; 0: the labels' own (25, as the dataset's).
    #: The ground truth is a Monte Carlo estimate too: with 25 samples a redrawn label differs
    #: on ~9 % of the candidates (``python -m studies.label_noise``), which caps what any
    #: policy's ranking can measure; 100 halves that at ~4x the ground truth's robust cost.
    robust_samples: Annotated[int, Range(ge=0, le=10_000)] = 0
    #: The policy; its image sampler's gripper is always the ground truth's.
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    #: "analytic" (the label rule), or "physics" / "both" (the same runs): every policy's grasp
    #: and up to ``physics_candidates`` first-round candidates are also executed in MuJoCo
    #: (:mod:`dexgen.physics.trials`, extra [physics]); the report opens with what holds there,
    #: beside the physical oracle, and gives the analytic outcome beside it.
    ground_truth: str = "analytic"
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    #: With a physical ground truth: execute up to this many of each trial's first-round
    #: candidates (a seeded random subset) in MuJoCo, rank them against what holds
    #: (``report["ranking_physics"]``: the GQ-CNN, the logistic baseline and the analytic ground
    #: truth itself as scores; images whose pose does not stand are left out) and judge the
    #: physical oracle by them. None: ``PHYSICS_CANDIDATES`` with a physical ground truth, else 0;
    #: 0: only the policies' grasps are executed (no physical oracle, no ranking).
    physics_candidates: Annotated[int | None, Range(ge=0, le=100_000)] = None
    #: The setup (a shipped name or a file, :mod:`dexgen.dataset.setups`) whose camera takes the
    #: trial images and whose gripper the ground truth and the sampler use; None: the model's own.
    #: Its values replace the state's camera, the sensor constants and the labels' gripper.
    setup: str | None = None
    #: The camera that takes the trial images instead of the state's (same poses, other
    #: intrinsics); each image is resampled to the state camera's focal lengths before any
    #: policy plans on it, as ``gqcnn plan`` resamples another camera's image
    #: (:mod:`dexgen.image_sampler.resample`). None: the state's camera.
    camera: Intrinsics | None = None
    #: An angular GQ-CNN's model folder (``gqcnn train configs/train_angular.yaml``): adds the
    #: dense policy, planning on the same images with the same sampler checks.
    dense_model: str | None = None

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError(f"trials must be >= 1, got {self.trials}")
        if self.physics_candidates and self.ground_truth == "analytic":
            raise ValueError("physics_candidates needs ground_truth physics or both")
        if self.ground_truth not in GROUND_TRUTHS:
            raise ValueError(f"ground_truth must be one of {GROUND_TRUTHS}, got "
                             f"{self.ground_truth!r}")

    @property
    def executed_candidates(self) -> int:
        """The first-round candidates per trial executed in MuJoCo (``physics_candidates``
        resolved)."""
        if self.ground_truth == "analytic":
            return 0
        return PHYSICS_CANDIDATES if self.physics_candidates is None else self.physics_candidates
