"""Backends: one interface for the MuJoCo plant and the pneumatic rig.

* :mod:`~mjsoft.backends.base` -- :class:`Backend` (``command``, ``read``, ``vent``, context manager),
  :class:`Report`, :class:`Telemetry`, :class:`DeviceFault`.
* :mod:`~mjsoft.backends.pipeline` -- lengths -> guarded pressures, shared by every backend.
* :mod:`~mjsoft.backends.protocol` -- wire protocol v1 (docs/protocol.md).
* :mod:`~mjsoft.backends.sim`, :mod:`~mjsoft.backends.pneumatic` -- the two backends.
* :mod:`~mjsoft.backends.regulator` -- the board's state machine in Python (the C core's twin).
* :mod:`~mjsoft.backends.fake_device` -- that core served on a pty or TCP, with faults, for tests and dry runs.
* :mod:`~mjsoft.backends.replay` -- command streams paced in real time, and the rig's run record.

The commands (``mjsoft drive``, ``mjsoft fake-device``) live in :mod:`mjsoft.cli.drive`; this package
imports neither the suite nor navigation.

Submodules are imported on use; this package imports only numpy.
"""
