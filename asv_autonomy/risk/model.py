"""The risk model: compiled BBN + evidence settings + which risk metric to use.

``RiskModel.prepare(snapshot)`` bundles everything the compiled kernels need
(:class:`~asv_autonomy.risk.kernels.RiskData`).  Static layers are computed once
per chart and memoised on the model (the chart is immutable).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from asv_autonomy.world.chart import Chart
from asv_autonomy.world.snapshot import WorldSnapshot
from asv_autonomy.risk.kernels import RiskData
from asv_autonomy.risk.layers import EvidenceSettings, StaticLayers, build_static_layers, traffic_arrays


def _readonly_view(a: np.ndarray) -> np.ndarray:
    """A C-contiguous read-only view: the compiled kernels are specialised on the array's
    writeability, and a chart that arrives writable (unpickled in a planner process, built by
    hand) would otherwise compile every kernel a second time."""
    v = np.ascontiguousarray(a).view()
    v.setflags(write=False)
    return v


@dataclass(eq=False)
class RiskModel:
    bbn: object                                   # asv_autonomy.risk.bbn.CompiledBBN
    evidence: EvidenceSettings = field(default_factory=EvidenceSettings)
    metric: str = "hazard"                        # "hazard": h = sum Pr; "consequence": c = sum C_i Pr
    consequences: tuple[float, float] = (1.0, 1.0)  # C_collision, C_grounding (used by "consequence")
    _static: dict = field(default_factory=dict, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def __post_init__(self):
        if self.metric not in ("hazard", "consequence"):
            raise ValueError(f"risk metric must be 'hazard' or 'consequence', got {self.metric!r}")

    @property
    def weights(self) -> np.ndarray:
        return np.array(self.consequences if self.metric == "consequence" else (1.0, 1.0), dtype=np.float64)

    def static_layers(self, chart: Chart) -> StaticLayers:
        key = id(chart)
        with self._lock:
            hit = self._static.get(key)
            if hit is not None and hit[0] is chart:
                return hit[1]
        layers = build_static_layers(chart, self.bbn, self.evidence)
        with self._lock:
            if len(self._static) > 8:       # a node sees one chart; experiments a handful
                self._static.clear()
            self._static[key] = (chart, layers)
        return layers

    def prepare(self, snapshot: WorldSnapshot, targets=None) -> RiskData:
        chart = snapshot.chart
        layers = self.static_layers(chart)
        tg = snapshot.targets if targets is None else targets
        return RiskData(
            shore_state=layers.shore_state,
            depth_state=layers.depth_state,
            grounding_state=layers.grounding_state,
            clearance_m=_readonly_view(chart.clearance_m),
            east_min_m=float(chart.bounds.east_min_m),
            north_min_m=float(chart.bounds.north_min_m),
            resolution_m=float(chart.resolution_m),
            table=self.bbn.flat_table(),
            strides=np.asarray(self.bbn.strides(), dtype=np.int64),
            weights=self.weights,
            dcpa_thresholds_m=np.asarray(self.bbn.thresholds["DCPA"], dtype=np.float64),
            cc_domain_m=float(self.evidence.collision_course_dcpa_m),
            tcpa_horizon_s=float(self.evidence.tcpa_horizon_s),
            cc_yes=int(self.bbn.positive_state["TargetOnCollisionCourse"]),
            gc_yes=int(self.bbn.positive_state["VesselOnGroundingCourse"]),
            targets=traffic_arrays(tg, snapshot.limits.safety_radius_m),
            cruise_speed_mps=float(snapshot.limits.cruise_speed_mps),
        )


def load_risk_model(bbn_path: str | None = None, *, evidence: EvidenceSettings | None = None,
                    metric: str = "hazard", consequences: tuple[float, float] = (1.0, 1.0),
                    cache_dir: str | None = None) -> RiskModel:
    """Compiled BBN from the disk cache (pgmpy only on a miss) wrapped as a RiskModel."""
    from asv_autonomy.risk.bbn import load_compiled_bbn

    bbn = load_compiled_bbn(bbn_path, cache_dir=cache_dir)
    return RiskModel(bbn, evidence or EvidenceSettings(), metric, tuple(consequences))
