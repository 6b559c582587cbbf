"""One rendered LiDAR frame of a hand-built scene, for the detector's tests."""

import numpy as np

from sim.lidar import car_1x32, level_pose
from sim.lidar_data import PointCloud
from sim.render import merged_cloud, render_rig
from sim.scene import SceneConfig, VehicleBox, assemble, build_static
from sim.traffic import RoadGeometry
from weather import WeatherContext, apply_weather

#: Roadside furniture off: a bare three-lane road (lanes centred at y = 0, -4, -8 m).
BARE = SceneConfig(guardrail=False, pole_spacing_m=1e6)

#: Where the rig stands, on the road's x axis (the ego lane's centre line is y = 0).
EGO_X = 500.0


def render(
    vehicles, rig=None, scene_config=BARE, seed=0, ego_x=EGO_X, weather=None, body=False
) -> tuple[PointCloud, np.ndarray]:
    """One frame of ``rig`` (default the car's HDL-32E) at ``(ego_x, 0)``, in the vehicle
    frame, after ``weather`` (a spec text) when given; and the sensor poses (s, 4, 4).
    With ``body`` the rig's vehicle occludes its sensors, as in the closed loop."""
    rig = car_1x32() if rig is None else rig
    ego = None
    if body:
        ego = VehicleBox(0, ego_x - rig.reference_x_m, 0.0, 0.0, rig.vehicle_length_m,
                         rig.vehicle_width_m, rig.vehicle_height_m, 0.0)  # fmt: skip
    scene = assemble(
        build_static(RoadGeometry.straight(3, length_m=2000), scene_config),
        list(vehicles),
        ego,
        window=(ego_x - 250, ego_x + 250),
    )
    pose = level_pose(ego_x, 0.0)
    rngs = [np.random.default_rng([seed, i]) for i in range(len(rig.sensors))]
    images = render_rig(scene, rig, pose, rngs)
    if weather is not None:
        images = [
            apply_weather(
                image,
                weather,
                np.random.SeedSequence([seed, i]),
                WeatherContext(world_to_sensor=np.linalg.inv(pose @ sensor_pose)),
            ).image
            for i, (image, sensor_pose) in enumerate(zip(images, rig.poses, strict=True))
        ]
    return merged_cloud(images), np.stack(rig.poses)
