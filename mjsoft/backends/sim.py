"""The MuJoCo plant behind the Backend interface: the same command stream as the rig.

Each command runs the shared :class:`~mjsoft.backends.pipeline.CommandPipeline` (check, clip,
pressure map, guard), hands the guarded pressures (Pa, the rig's unit) straight to the pressure plant of
``SoftArmPhysics`` and steps one control period.
"""

from __future__ import annotations

import math

import numpy as np

from mjsoft.backends.base import Backend, DeviceFault, Report, Telemetry, report_entry
from mjsoft.backends.pipeline import CommandPipeline


class SimBackend(Backend):
    """SoftArmPhysics (pressure plant) as a backend.

    Args:
        arm: :class:`mjsoft.arm.Arm`.
        physics: an existing pressure-plant physics (``set_pressures(p)``, ``step(n)``,
            ``chamber_lengths()``, ``tip_position()``, ``timestep()``); default:
            ``SoftArmPhysics.build(arm, scene, plant="pressure")`` on :meth:`open`.
        scene: passed to ``SoftArmPhysics.build``.
        pressure_map: ``"paper"`` | ``"calibrated"`` | a map object: the pipeline's map (and the one the
            measured pressures are read with). Default: the given physics' own map, else the paper's.
        dt: control period, s.  slew_rate: Pa/s.
        build_kwargs: more ``SoftArmPhysics.build`` arguments (``links_per_segment``, ``gravity`` ...).
    """

    def __init__(self, arm, physics=None, *, scene=None, pressure_map: str | None = None,
                 dt: float | None = None, slew_rate: float | None = None, **build_kwargs):
        self.arm_params = arm
        self.physics = physics
        self.scene = scene
        self.build_kwargs = build_kwargs
        if pressure_map is None:            # the plant's own map, else the arm's
            pressure_map = getattr(physics, "pressure_map", None)
        self.pipeline = CommandPipeline(arm, pressure_map, dt=dt, slew_rate=slew_rate)
        self.n = arm.n_chambers
        self.state = "CLOSED"
        self._n_steps = 1
        self._seq = 0
        self._t = 0.0
        self._log: list[dict] = []

    def open(self) -> None:
        from mjsoft.plants import PressurePlant

        if self.physics is None:
            from mjsoft.physics import SoftArmPhysics
            self.physics = SoftArmPhysics.build(self.arm_params, scene=self.scene, plant="pressure",
                                                **self.build_kwargs)
        if not isinstance(self.physics.plant, PressurePlant):
            raise ValueError(f"SimBackend drives the pressure plant, got the {self.physics.plant.name} plant")
        h = float(self.physics.timestep())
        self._n_steps = max(1, int(round(self.pipeline.dt / h)))
        if not math.isclose(self._n_steps * h, self.pipeline.dt, rel_tol=1e-6):
            # the period actually simulated; the slew step (rate × period) follows it
            self.pipeline.dt = self._n_steps * h
        self.state = "VENTED"

    def arm(self) -> None:
        if self.state == "CLOSED":
            raise DeviceFault("arm() before open()")
        self.pipeline.reset()
        self.state = "ARMED"

    def _lengths(self) -> np.ndarray:
        return np.asarray(self.physics.chamber_lengths(), dtype=float)

    def command(self, lengths) -> Report:
        if self.state != "ARMED":
            raise DeviceFault(f"command() on a plant that is {self.state}")
        stage = self.pipeline(lengths)
        self.physics.set_pressures(stage.p_guarded)
        self.physics.step(self._n_steps)
        self._seq += 1
        self._t += self._n_steps * float(self.physics.timestep())
        measured = np.asarray(self.pipeline.map.pressure(self._lengths()), dtype=float)
        report = Report(self._seq, self._t, stage.q_command, stage.q_clipped, stage.p_target,
                        stage.p_guarded, measured, stage.flags(), self.state)
        self._log.append(report_entry(report))
        status = getattr(self.physics, "status", None)
        if isinstance(status, str) and status.lower() in ("diverged", "unstable"):
            self.vent()
            raise DeviceFault(f"the simulation {status.lower()}; vented")
        return report

    def read(self) -> Telemetry:
        q = self._lengths()
        tip = np.asarray(self.physics.tip_position(), dtype=float)
        return Telemetry(self._t, np.asarray(self.pipeline.map.pressure(q), dtype=float), q, self.state,
                         tip=tip)

    def vent(self) -> bool:
        """Zero pressure on every channel."""
        self.pipeline.reset()
        if self.physics is not None and self.state != "CLOSED":
            self.physics.set_pressures(np.zeros(self.n))
            self._log.append({"kind": "vent", "seq": self._seq, "t": self._t})
            self.state = "VENTED"
        return True

    def close(self) -> None:
        self.state = "CLOSED"

    def log(self) -> list[dict]:
        return list(self._log)
