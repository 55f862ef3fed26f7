"""tpf: models, controllers and a virtual rig for a twisted polymeric fibre actuator."""

from ._version import __version__  # noqa: F401
