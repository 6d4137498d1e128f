"""The oracle: a privileged planner that tries grasps in the simulator before it commits.

**Not a baseline to beat on equal terms.** At every attempt the oracle draws candidate
grasps exactly as ``graspbench ceiling`` does (the dataset labeller's depth sampler plus
uniform draws, lifted with the observed depth), executes each from the scene's saved
state with the labeller's sweep, screen and full confirmation, and returns one that
succeeded. Among successes it prefers the one that moved the other objects least. Its
success or removal rate is therefore what top-down grasps of this benchmark can win on
the same trials, up to the candidates' coverage: on an isolated protocol it is the
protocol's ceiling, trial by trial; on a clutter-type protocol it is the reference every
planner's removals are divided by (``graspbench report`` shows that share).

The oracle needs the simulator, which an ordinary planner never sees: the runner hands it
the environment through the privileged hook :meth:`OraclePlanner.attach`, called at the
start of each trial or round (see :func:`graspbench.planners.attach_simulation`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from graspbench.dataset.labeller import Candidate, LabelConfig, Labeller, draw_candidates
from graspbench.grasp import Grasp
from graspbench.planners import Observation

DEFAULT_CANDIDATES = 96
"""Candidate grasps the oracle may execute per attempt (the ceiling's default)."""
DEFAULT_CHOICES = 3
"""Successful candidates compared for their disturbance before the oracle commits."""
UNDISTURBED_M = 0.001
"""A success that moves no other object further than this (m) is taken at once."""


class OracleError(RuntimeError):
    """The oracle was asked to plan without a simulator attached."""


@dataclass(frozen=True)
class Trial:
    """What one candidate did when the oracle executed it from the saved state.

    Attributes:
        grasp: The image-space candidate (px, rad).
        success: It lifted its target under the benchmark's full execution, touching no
            other object on the way down.
        disturbance_m: Largest displacement of another object's base (m) after it.
    """

    grasp: Grasp
    success: bool
    disturbance_m: float


class OraclePlanner:
    """Executes candidate grasps in the simulator and returns one that works.

    Args:
        candidates: Candidates executed per attempt at most (at least 1).
        choices: Successes compared before committing to the least disturbing (at least
            1; 1 takes the first success, as the ceiling counts it).
    """

    name = "oracle"
    privileged = True
    """Uses the simulator: never a baseline on equal terms (see the module)."""

    def __init__(self, candidates: int = DEFAULT_CANDIDATES, choices: int = DEFAULT_CHOICES):
        if int(candidates) < 1:
            raise ValueError(f"candidates must be at least 1, got {candidates}")
        if int(choices) < 1:
            raise ValueError(f"choices must be at least 1, got {choices}")
        self.candidates = int(candidates)
        self.choices = int(choices)
        self._env = None
        self._seeds: np.random.SeedSequence | None = None
        self._attempt = 0
        self.last_trials: list[Trial] = []
        """Every candidate executed for the last plan, in the order tried."""

    def attach(self, env, seeds: np.random.SeedSequence) -> None:
        """The privileged hook: the environment of the unit that begins, and its seeds.

        Args:
            env: The protocol's ``PlanarGraspEnv``, just reset to the unit's scene.
            seeds: The unit's candidate seed sequence; attempt 0 draws from it exactly as
                ``graspbench ceiling`` does for the same trial, later attempts from its
                children.
        """
        self._env = env
        self._seeds = seeds
        self._attempt = 0

    def reset(self) -> None:
        """A new trial or round: count attempts from 0."""
        self._attempt = 0

    def _generator(self) -> np.random.Generator:
        seeds = self._seeds
        assert seeds is not None
        if self._attempt == 0:
            return np.random.default_rng(seeds)
        child = np.random.SeedSequence(seeds.entropy, spawn_key=(*seeds.spawn_key, self._attempt))
        return np.random.default_rng(child)

    def plan(self, observation: Observation, rng: np.random.Generator) -> list[Grasp]:
        """A grasp that succeeded from the current state, else the best untried guess.

        The planner's ``rng`` is not used: candidates come from the attached seeds, so an
        isolated trial draws the ceiling's candidates.

        Raises:
            OracleError: No environment was attached (the oracle runs only under the
                benchmark's runner).
        """
        if self._env is None or self._seeds is None:
            raise OracleError(
                "the oracle needs the simulator: it runs under graspbench run, not on a bare "
                "observation"
            )
        env = self._env
        scene = env.scene
        config = LabelConfig(attempts=self.candidates, max_labels=self.candidates, confirm=True)
        candidates = draw_candidates(env.depth, scene.camera, self._generator(), config)
        self._attempt += 1
        labeller = Labeller(
            scene.world, scene.gripper, scene.camera, env.depth, env.segmentation, scene.execution
        )
        try:
            trials = self._try(labeller, candidates, config)
            labeller.restore()
        finally:
            labeller.release()
        self.last_trials = trials
        successes = sorted(
            (t for t in trials if t.success), key=lambda t: t.disturbance_m
        )  # stable: equal disturbances keep the order tried
        if successes:
            return [t.grasp for t in successes]
        return [_fallback(candidates, labeller, observation)]

    def _try(
        self, labeller: Labeller, candidates: list[Candidate], config: LabelConfig
    ) -> list[Trial]:
        trials: list[Trial] = []
        found = 0
        for candidate in candidates:
            ok = labeller.attempt(candidate.grasp, config)  # restored afterwards
            moved = labeller.last_disturbance_m
            trials.append(Trial(candidate.grasp, ok, moved))
            if ok:
                found += 1
                if moved < UNDISTURBED_M or found >= self.choices:
                    break
        labeller.gripper.park()
        return trials


def _fallback(candidates: list[Candidate], labeller: Labeller, observation: Observation) -> Grasp:
    """No candidate succeeded: the first one centred on an object, else the image centre."""
    for candidate in candidates:
        if labeller.target_of(candidate.grasp) is not None:
            return candidate.grasp
    if candidates:
        return candidates[0].grasp
    height, width = observation.depth.shape
    return Grasp((width - 1) / 2, (height - 1) / 2, 0.0, 1.0)
