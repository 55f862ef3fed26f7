"""The one controller factory: :class:`ControllerSpec` (eqs. 8-13 and variants) and :func:`build_controller` for every
name of :data:`CONTROLLERS`; what is missing raises ProvenanceError, nothing falls back to the shipped data."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

from ..errors import ParameterError, ProvenanceError
from ..identify import IdentificationResult
from ..params import AngleModel, ControllerConfig, ThermalModel, expect
from ..selection import select_angle_model
from .antagonistic import make_antagonistic_controller
from .estimate import EstimatorOptions, ModelEstimator
from .kalman import design_kalman, make_kalman_controller
from .pi import EstimatedTemperatureController
from .mpc import make_mpc_controller
from .preview import make_preview_controller
from .variants import ANTI_WINDUP, FF_RESISTANCE, VariantController

__all__ = ["ControllerSpec", "PAPER_CONTROLLERS", "PREDICTIVE_CONTROLLERS", "CONTROLLERS", "build_controller",
           "angle_model_for", "predictive_angle_model", "split_models"]

#: The paper's two controllers (Table III).
PAPER_CONTROLLERS = ("feedback", "proposed")
#: The controllers that use the trajectory ahead (:mod:`tpf.control.preview`, :mod:`tpf.control.mpc`).
PREDICTIVE_CONTROLLERS = ("preview", "mpc")
#: Every controller :func:`build_controller` makes by name.
CONTROLLERS = PAPER_CONTROLLERS + ("kalman", "antagonistic") + PREDICTIVE_CONTROLLERS


def angle_model_for(kind: str, identified) -> AngleModel:
    """:func:`predictive_angle_model` for the predictive controllers, else eq. (1) (``identified.angle``)."""
    return predictive_angle_model(identified) if kind in PREDICTIVE_CONTROLLERS else identified.angle


def predictive_angle_model(angle: AngleModel | IdentificationResult, data_dir=None) -> AngleModel:
    """The predictive controllers' angle model, chosen from the records (:func:`select_angle_model`) of an
    IdentificationResult (kept in its ``memo``) or of ``data_dir``; an ``angle`` beyond eq. (1) is kept."""
    if isinstance(angle, IdentificationResult):
        if "angle_selection" not in angle.memo:
            data = angle.require_data("the predictive controllers' angle model")
            angle.memo["angle_selection"] = select_angle_model(data)
        return angle.memo["angle_selection"].model
    if not angle.is_linear:
        return angle
    if data_dir is None:
        raise ProvenanceError("the predictive controllers' angle model needs the identification records: pass the "
                              "IdentificationResult, data_dir=, or an AngleModel with a structure beyond eq. (1)")
    return _selected_model(*_records_key(data_dir))


def _records_key(directory) -> tuple[str, tuple]:
    d = Path(directory).resolve()
    files = tuple(sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in d.iterdir() if p.is_file())) \
        if d.is_dir() else ()
    return str(d), files


@lru_cache(maxsize=16)
def _selected_model(directory: str, files: tuple) -> AngleModel:  # noqa: ARG001 - files: part of the key
    return select_angle_model(directory).model


def split_models(identified: IdentificationResult | ThermalModel, angle: AngleModel | None = None
                 ) -> tuple[ThermalModel, AngleModel, IdentificationResult | None]:
    """``(thermal, angle, ident)`` from ``(ident,)`` or ``(thermal, angle)``; ParameterError for both or neither."""
    if isinstance(identified, IdentificationResult):
        if angle is not None:
            raise ParameterError("pass either an IdentificationResult or (thermal, angle), not both")
        return identified.thermal, identified.angle, identified
    if angle is None and not isinstance(identified, ThermalModel):
        raise ParameterError("need an IdentificationResult (tpf.identify(directory)) or a ThermalModel and an "
                             f"AngleModel, got {type(identified).__name__}")
    if angle is None:
        raise ParameterError("a ThermalModel alone is not enough: pass the IdentificationResult "
                             "(tpf.identify(directory)), or the thermal and the angle model")
    return expect(identified, ThermalModel, "thermal (eq. 7)"), expect(angle, AngleModel, "angle (eq. 1)"), None


@dataclass(frozen=True)
class ControllerSpec:
    """One of the paper's controllers (``feedforward``: proposed, eqs. 8 and 11) or a variant, read by the batch;
    fields of EstimatedTemperatureController, ModelEstimator and VariantController."""

    thermal: ThermalModel
    angle: AngleModel
    config: ControllerConfig = field(default_factory=ControllerConfig)
    feedforward: bool = True
    ff_previous: str = "desired"
    max_rise_K: float = 115.0
    u_ff_limit: float | None = None
    estimator_options: EstimatorOptions = field(default_factory=EstimatorOptions)
    plausible_dR: float = 0.6
    anti_windup: str = "none"
    tracking_time_s: float | None = None
    ff_resistance: str = "measured"
    ff_reference_C: float = 25.0
    name: str | None = None

    def __post_init__(self) -> None:
        expect(self.thermal, ThermalModel, "thermal (eq. 7)")
        expect(self.angle, AngleModel, "angle (eq. 1)")
        expect(self.config, ControllerConfig, "config")
        if self.anti_windup not in ANTI_WINDUP:
            raise ParameterError(f"anti_windup must be one of {ANTI_WINDUP}, got {self.anti_windup!r}")
        if self.ff_resistance not in FF_RESISTANCE:
            raise ParameterError(f"ff_resistance must be one of {FF_RESISTANCE}, got {self.ff_resistance!r}")
        if abs(self.thermal.dt_s - self.config.dt_s) > 1e-12:
            raise ParameterError(f"thermal model is for dt = {self.thermal.dt_s} s, "
                                 f"controller runs at {self.config.dt_s} s")

    @classmethod
    def of(cls, kind: str, thermal: ThermalModel, angle: AngleModel, **changes: Any) -> ControllerSpec:
        """``"feedback"`` or ``"proposed"``, with ``changes``."""
        if kind not in PAPER_CONTROLLERS:
            raise ParameterError(f"unknown controller {kind!r}: choose one of {', '.join(PAPER_CONTROLLERS)}")
        return cls(thermal, angle, feedforward=(kind == "proposed"), **changes)

    def replace(self, **changes: Any) -> ControllerSpec:
        return replace(self, **changes)

    @property
    def is_variant(self) -> bool:
        return self.anti_windup != "none" or self.ff_resistance != "measured"

    @property
    def label(self) -> str:
        if self.name is not None:
            return self.name
        name = "proposed" if self.feedforward else "feedback"
        if self.anti_windup != "none":
            name += f"+{self.anti_windup}"
        if self.ff_resistance != "measured":
            name += f"(dR {self.ff_resistance})"
        return name

    def build(self, bridge) -> EstimatedTemperatureController:
        """The single-run controller with this behaviour for a rig with ``bridge``."""
        c = self.config
        est = ModelEstimator(self.thermal, bridge, c.v_min_V, c.dt_s, options=self.estimator_options,
                             plausible_dR=self.plausible_dR)
        common = dict(config=c, feedforward=self.feedforward, estimator=est, ff_previous=self.ff_previous,
                      max_rise_K=self.max_rise_K, u_ff_limit=self.u_ff_limit)
        if not self.is_variant:
            ctrl = EstimatedTemperatureController(self.thermal, self.angle, bridge, **common)
            if self.name is not None:
                ctrl.name = self.name
            return ctrl
        return VariantController(self.thermal, self.angle, bridge, anti_windup=self.anti_windup,
                                 tracking_time_s=self.tracking_time_s, ff_resistance=self.ff_resistance,
                                 ff_reference_C=self.ff_reference_C, name=self.label, **common)


def build_controller(kind: str, identified: IdentificationResult | ThermalModel, *args: Any,
                     config: ControllerConfig | None = None, estimator_options: EstimatorOptions | None = None,
                     **kwargs: Any):
    """One of :data:`CONTROLLERS`: ``(kind, ident, rig[, config])`` or ``(kind, thermal, angle, rig[, config])``. From
    explicit models the Kalman controller needs ``design=`` or ``data=`` (else ProvenanceError); ``kwargs`` are the
    fields of :class:`ControllerSpec` for the paper's two, else the ``make_*_controller``'s. Raises ParameterError
    (unknown kind, wrong call) and FitError (records the two-node model cannot fit)."""
    if kind not in CONTROLLERS:
        raise ParameterError(f"unknown controller {kind!r}: choose one of {', '.join(CONTROLLERS)}")
    if isinstance(identified, IdentificationResult):
        if len(args) not in (1, 2):
            raise ParameterError("build_controller(kind, ident, rig[, config])")
        rig, config = args[0], args[1] if len(args) == 2 else config
        if kind == "kalman" and "design" not in kwargs:
            if "data" in kwargs:
                raise ParameterError("the Kalman design follows the IdentificationResult's records: "
                                     "pass either the IdentificationResult or data=, not both")
            kwargs["design"] = design_kalman(identified)
        thermal, angle = identified.thermal, angle_model_for(kind, identified)
    else:
        if len(args) not in (2, 3):
            raise ParameterError("build_controller(kind, thermal, angle, rig[, config]) or "
                                 "build_controller(kind, ident, rig)")
        angle, rig, config = args[0], args[1], args[2] if len(args) == 3 else config
        thermal, angle, _ = split_models(identified, angle)
    if kind in PAPER_CONTROLLERS:
        config = config if config is not None else ControllerConfig(dt_s=rig.sample_period_s)
        options = estimator_options if estimator_options is not None else EstimatorOptions()
        return ControllerSpec.of(kind, thermal, angle, config=config, estimator_options=options,
                                 **kwargs).build(rig.bridge)
    if estimator_options is not None:
        kwargs["estimator_options"] = estimator_options
    make = {"kalman": make_kalman_controller, "antagonistic": make_antagonistic_controller,
            "preview": make_preview_controller, "mpc": make_mpc_controller}[kind]
    return make(thermal, angle, rig, config=config, **kwargs)
