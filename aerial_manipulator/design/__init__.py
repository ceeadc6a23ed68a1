"""Vehicle design tools (thesis ch. 4): arm workspace, payload map, thrust and flight-time budget.

ROS-free (numpy/scipy; matplotlib only in :mod:`aerial_manipulator.design.figures` and for
point-in-polygon tests). Every entry point takes the vehicle build from
:func:`aerial_manipulator.vehicle_config.load_vehicle_config`, so a changed link length or
motor gives the answers again in seconds (the ``design`` command).
"""
from aerial_manipulator.design.budget import (
    PowerModel, VehicleBudget, budget_markdown, compute_budget)
from aerial_manipulator.design.payload_map import (
    LIMIT_NAMES, PayloadLimits, PayloadMap, PayloadModel, compute_payload_map,
    headline_payloads, payload_limits, pitch_authority_nm)
from aerial_manipulator.design.workspace import (
    JointLimits, Workspace, compute_workspace, inverse_kinematics, workspace_from_config)

__all__ = [
    'JointLimits', 'Workspace', 'compute_workspace', 'inverse_kinematics',
    'workspace_from_config', 'LIMIT_NAMES', 'PayloadLimits', 'PayloadMap', 'PayloadModel',
    'compute_payload_map', 'headline_payloads', 'payload_limits', 'pitch_authority_nm',
    'PowerModel', 'VehicleBudget', 'budget_markdown', 'compute_budget',
]
