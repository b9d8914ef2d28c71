"""The result of one extraction: every stage's record, the limb fit and what its conic says, or a failure."""

from __future__ import annotations

from dataclasses import dataclass, field

from opnav.failure import Failure, FailureCode
from opnav.image.saturation import Saturation
from opnav.image.gradient import EdgeCandidates
from opnav.limb.conic_los import ConicMeasurement
from opnav.limb.ellipse_fit import LimbFit
from opnav.limb.points import LimbOffsetProfile, LimbPoints
from opnav.limb.pseudo_edge import PseudoEdgeRemoval
from opnav.limb.segmentation import Segmentation


@dataclass(frozen=True)
class ExtractionResult:
    """All stage results of one image. ``status`` is "ok" or a :class:`~opnav.failure.FailureCode`
    value; ``reason`` explains it.

    Stages that did not run are None. ``timings_ms`` maps stage name → wall time, ms.
    ``noise_dn``: background noise σ, DN (at least the rounding noise 1/√12 for integer images).
    ``limb_offsets``: after a photometric correction (``opnav.measure.limb_offset.correct_extraction``),
    the predicted offset profile; ``limb_points`` are then the corrected points the fit used (the raw
    ones are ``uv + δ(φ)·n``).
    ``saturation``: the image's saturation level, where it came from and the saturated pixels and limb points
    (``opnav.limb.saturated_points``; None when the extraction stopped before its limb points).
    Falsy when the extraction failed, so callers can write ``if not result:``.
    """

    method: str
    status: str
    reason: str
    segmentation: Segmentation | None = None
    edges: EdgeCandidates | None = None
    pseudo_edges: PseudoEdgeRemoval | None = None
    limb_points: LimbPoints | None = None
    fit: LimbFit | None = None
    measurement: ConicMeasurement | None = None
    noise_dn: float = float("nan")
    timings_ms: dict[str, float] = field(default_factory=dict)
    limb_offsets: LimbOffsetProfile | None = None
    saturation: Saturation | None = None

    def __bool__(self) -> bool:
        return self.status == "ok"

    @property
    def failure(self) -> Failure | None:
        """The failure as a :class:`~opnav.failure.Failure`, None when the extraction succeeded."""
        return None if self else Failure(FailureCode(self.status), self.reason)

    @classmethod
    def failed(cls, method: str, failure: Failure, timings: dict[str, float], **stages) -> ExtractionResult:
        """A failed extraction with the stages that ran before ``failure``."""
        return cls(method=method, status=str(failure.code), reason=failure.reason, timings_ms=timings, **stages)


__all__ = ["ExtractionResult"]
