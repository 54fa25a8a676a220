"""The physics scene builder: one definition of the world both packages simulate.

sim_hw's emulated world (the "real" physics), the interaction protocol of §4.3 and the
onboard imagination all start from :class:`PhysicsWorld`: a PyBullet client in DIRECT
mode with gravity, a flat ground and the solver settings below.

Timestep. PyBullet's default is 1/240 s. Here it is 1/200 s (5 ms): ten substeps per
50 ms log sample of the protocol, so samples fall exactly on step boundaries, and 17 %
fewer steps than the default. Measured against 1/1000 s (``tests/test_physics.py``):
the distance driven in one second at full speed agrees to 0.1 %, the displacement of a
box pushed head-on for 10 s to 4 % (0.364 m against 0.377 m; 1/240 s gives 0.368 m,
1/100 s 0.343 m, 9 % short). Ten solver iterations (PyBullet's default is 50) keep the
wheel/ground contact stable at this step and cost a third of the time.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType

__all__ = [
    "DEFAULT_TIMESTEP_S",
    "GRAVITY_M_S2",
    "PhysicsConfig",
    "PhysicsWorld",
]

DEFAULT_TIMESTEP_S = 1.0 / 200.0
GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class PhysicsConfig:
    timestep_s: float = DEFAULT_TIMESTEP_S
    solver_iterations: int = 10
    ground_friction: float = 1.0
    gravity_m_s2: float = GRAVITY_M_S2


class PhysicsWorld:
    """A PyBullet DIRECT client with the shared world settings.

    Lifecycle: the constructor takes configuration only; ``open()`` (or ``with``)
    connects; ``close()`` is idempotent.
    """

    def __init__(self, config: PhysicsConfig | None = None) -> None:
        self.config = config or PhysicsConfig()
        self.client_id: int = -1
        self.ground_id: int = -1

    # -- lifecycle -------------------------------------------------------------------
    def open(self) -> PhysicsWorld:
        import pybullet as p

        if self.client_id >= 0:
            return self
        self.client_id = p.connect(p.DIRECT)
        self.reset()
        return self

    def reset(self) -> None:
        """Remove every body and rebuild the ground (``resetSimulation``)."""
        import pybullet as p

        c = self.client_id
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0.0, 0.0, -self.config.gravity_m_s2, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.config.timestep_s,
            numSolverIterations=self.config.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=c)
        self.ground_id = p.createMultiBody(0.0, plane, physicsClientId=c)
        p.changeDynamics(
            self.ground_id, -1, lateralFriction=self.config.ground_friction, physicsClientId=c
        )

    def close(self) -> None:
        import pybullet as p

        if self.client_id >= 0:
            p.disconnect(physicsClientId=self.client_id)
            self.client_id = -1

    def __enter__(self) -> PhysicsWorld:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- stepping --------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        import pybullet as p

        c = self.client_id
        for _ in range(n):
            p.stepSimulation(physicsClientId=c)

    def steps_for(self, duration_s: float) -> int:
        """Number of whole steps in ``duration_s`` (rounded to the nearest step)."""
        return round(duration_s / self.config.timestep_s)

    def save_state(self) -> int:
        import pybullet as p

        return p.saveState(physicsClientId=self.client_id)

    def restore_state(self, state_id: int) -> None:
        import pybullet as p

        p.restoreState(stateId=state_id, physicsClientId=self.client_id)

    def remove_state(self, state_id: int) -> None:
        import pybullet as p

        p.removeState(state_id, physicsClientId=self.client_id)
