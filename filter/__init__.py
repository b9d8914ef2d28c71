"""opnav EKF: dynamics, measurement models and the filterpy Extended Kalman Filter wrapper.

Typical use, one frame at a time (see :mod:`filter.ekf`)::

    nav = NavFilter(NavConfig(model=ModelKind.LOS_DIAMETER), body)
    step = nav.process_frame(frame, measurement_or_None)      # -> FilterStep
    summary = nav.summary()                                   # -> FilterSummary
    track = rts_smooth(nav.steps)                             # optional, post-flight
    band = nees_band(nav.steps)                               # one run's NEES band (correlated errors)
"""

from filter.ekf import FilterStep, FilterSummary, NavConfig, NavFilter
from filter.init import InitConfig, InitMode, Prior
from filter.models import ModelKind
from filter.nees_band import NeesBand, NeesBandRecorder, nees_band
from filter.smoother import SmoothedTrack, rts_smooth

__all__ = [
    "FilterStep", "FilterSummary", "InitConfig", "InitMode", "ModelKind", "NavConfig", "NavFilter", "NeesBand",
    "NeesBandRecorder", "Prior", "SmoothedTrack", "nees_band", "rts_smooth",
]
