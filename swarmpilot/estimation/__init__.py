"""Pure state estimation: the per-vehicle Kalman filter, its typed inputs and measurement models."""

from swarmpilot.estimation.filter import FilterParams, FilterStats, VehicleFilter, ci_weight
from swarmpilot.estimation.types import (
    Estimate,
    FlowSample,
    GlobalFix,
    ImuSample,
    NeighbourEstimate,
    NeighbourObservation,
    RangeSample,
)

__all__ = ["Estimate", "FilterParams", "FilterStats", "FlowSample", "GlobalFix", "ImuSample",
           "NeighbourEstimate", "NeighbourObservation", "RangeSample", "VehicleFilter", "ci_weight"]
