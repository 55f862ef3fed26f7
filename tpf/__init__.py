"""tpf: models, controllers and a virtual rig for a twisted polymeric fibre actuator."""

from . import _compat

_compat.install()
