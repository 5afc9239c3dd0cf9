"""Sensors: IMU placement on the body, virtual sensor readings, and noise models.

Convention (docs/design.md §3): sensor ``s`` on segment ``k`` measures ``R_IS(t)`` with
``R_WI @ R_IS(t) = R_WB_k(x(t)) @ R_BS``; accelerometers measure the specific force
``R_WS^T (a_W - g_W)`` (``+9.81`` m/s^2 up at rest, ``g_W = (0, 0, -9.81)``), gyroscopes the
angular velocity of ``S`` in ``S`` (rad/s). Metres, seconds, radians; quaternions (w, x, y, z).
"""

from vimocap.sensors.noise import AccelerometerNoise, GyroscopeNoise, ImuNoise, OrientationNoise, random_walk
from vimocap.sensors.placement import (
    DEFAULT_SENSOR_SPECS,
    ROLES,
    ImuPlacement,
    PlacementConfig,
    SensorSpec,
    check_placements,
    default_placement,
    place_sensor,
    place_sensors,
    placements_from_dict,
    placements_to_dict,
    surface_distance,
)
from vimocap.sensors.virtual import (
    GRAVITY_W,
    STANDARD_GRAVITY,
    ImuSignals,
    sensor_poses,
    virtual_imu,
    virtual_imu_from_derivatives,
    virtual_orientations,
)

__all__ = [
    "ROLES", "ImuPlacement", "SensorSpec", "PlacementConfig", "DEFAULT_SENSOR_SPECS",
    "place_sensor", "place_sensors", "default_placement", "check_placements", "surface_distance",
    "placements_to_dict", "placements_from_dict",
    "GRAVITY_W", "STANDARD_GRAVITY", "ImuSignals", "sensor_poses", "virtual_orientations", "virtual_imu",
    "virtual_imu_from_derivatives",
    "OrientationNoise", "AccelerometerNoise", "GyroscopeNoise", "ImuNoise", "random_walk",
]
