"""Backends: one interface for the MuJoCo plant and the pneumatic rig.

* :mod:`~mjsoft.backends.base` -- :class:`Backend` (``command``, ``read``, ``vent``, context manager),
  :class:`Report`, :class:`Telemetry`, :class:`DeviceFault`.
* :mod:`~mjsoft.backends.pipeline` -- lengths -> guarded pressures, shared by every backend.
* :mod:`~mjsoft.backends.protocol` -- wire protocol v1 (docs/protocol.md).
* :mod:`~mjsoft.backends.sim`, :mod:`~mjsoft.backends.pneumatic` -- the two backends.
* :mod:`~mjsoft.backends.fake_device` -- the firmware side in Python, for tests and dry runs.
* :mod:`~mjsoft.backends.drive` -- ``mjsoft drive`` and ``mjsoft fake-device``.

Submodules are imported on use; this package imports only numpy.
"""
