"""What the live view shows, built from arrays (no rclpy): Foxglove scene entities and plot rows.

The 3D scene is in the messages' frame (chordata_base: z down along the arm at rest); a fixed
transform from 'world' (z up) turns it over so the arm hangs down in the app, as it does in the
lab.  Plots get JSON rows with the ROS field names (pressures_kpa, tracking_error_m, ...), in SI
units as on the topics, plus millimetres where a person reads them (the tracking row).
"""
from __future__ import annotations

import numpy as np
from foxglove.messages import (
    Color,
    FrameTransform,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

WORLD = 'world'
TIP_COLOUR = Color(r=1.0, g=0.3, b=0.2, a=1.0)
TRAIL_COLOUR = Color(r=1.0, g=0.6, b=0.2, a=0.8)
REFERENCE_COLOUR = Color(r=0.2, g=0.9, b=0.3, a=0.9)
BACKBONE_COLOUR = Color(r=0.2, g=0.6, b=1.0, a=1.0)
IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def stamp(t_ns: int) -> Timestamp:
    return Timestamp(sec=int(t_ns) // 1_000_000_000, nsec=int(t_ns) % 1_000_000_000)


def points(xyz) -> list[Point3]:
    return [Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(xyz, float).reshape(-1, 3)]


def sphere(xyz, diameter_m, colour) -> SpherePrimitive:
    p = np.asarray(xyz, float)
    return SpherePrimitive(pose=Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                     orientation=IDENTITY),
                           size=Vector3(x=diameter_m, y=diameter_m, z=diameter_m), color=colour)


def line(xyz, thickness_m, colour) -> LinePrimitive:
    return LinePrimitive(type=LinePrimitiveLineType.LineStrip, pose=Pose(position=Vector3(x=0.0, y=0.0, z=0.0),
                                                                           orientation=IDENTITY),
                         thickness=thickness_m, scale_invariant=False, points=points(xyz), color=colour)


def world_transform(t_ns: int, frame: str) -> FrameTransform:
    """world (z up) -> chordata_base (z down): half a turn about x."""
    return FrameTransform(timestamp=stamp(t_ns), parent_frame_id=WORLD, child_frame_id=frame,
                          translation=Vector3(x=0.0, y=0.0, z=0.0), rotation=Quaternion(x=1.0, y=0.0, z=0.0, w=0.0))


def tip_scene(trail_xyz, t_ns: int, frame: str) -> SceneUpdate:
    """The newest tip as a sphere, and the trail of the last ones."""
    trail = np.asarray(trail_xyz, float).reshape(-1, 3)
    lines = [line(trail, 0.002, TRAIL_COLOUR)] if len(trail) > 1 else []
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t_ns), frame_id=frame, id='tip',
                                             spheres=[sphere(trail[-1], 0.012, TIP_COLOUR)], lines=lines)])


def reference_scene(path_xyz, target_xyz, t_ns: int, frame: str) -> SceneUpdate:
    """The whole reference path as a line, and where it is now as a small sphere."""
    spheres = [sphere(target_xyz, 0.008, REFERENCE_COLOUR)] if target_xyz is not None else []
    return SceneUpdate(entities=[SceneEntity(timestamp=stamp(t_ns), frame_id=frame, id='reference',
                                             lines=[line(path_xyz, 0.0015, REFERENCE_COLOUR)], spheres=spheres)])


def backbone_scene(strips, spheres_xyz, t_ns: int, frame: str) -> SceneUpdate:
    """The backbone as the sim draws it in its MarkerArray: line strips and spheres."""
    return SceneUpdate(entities=[SceneEntity(
        timestamp=stamp(t_ns), frame_id=frame, id='backbone',
        lines=[line(s, 0.01, BACKBONE_COLOUR) for s in strips if len(s) > 1],
        spheres=[sphere(p, 0.015, TIP_COLOUR) for p in spheres_xyz])])


def reference_at(t_s: float, path_t, path_xyz):
    """The reference where it should be at t_s (linear between poses; held before the first and after
    the last, as the controller samples it); None for an empty path."""
    path_t = np.asarray(path_t, float)
    xyz = np.asarray(path_xyz, float).reshape(-1, 3)
    if len(path_t) == 0:
        return None
    return np.array([np.interp(t_s, path_t, xyz[:, k]) for k in range(3)])


def tracking_row(tip_xyz, ref_xyz) -> dict:
    """Tip and reference in millimetres, and the distance between them."""
    tip = np.asarray(tip_xyz, float) * 1e3
    row: dict[str, dict[str, float] | float] = {'tip_mm': dict(zip('xyz', tip.tolist()))}
    if ref_xyz is not None:
        ref = np.asarray(ref_xyz, float) * 1e3
        row['reference_mm'] = dict(zip('xyz', ref.tolist()))
        row['error_mm'] = float(np.linalg.norm(tip - ref))
    return row


def json_schema(properties: dict) -> dict:
    """A JSON schema the app uses to offer the fields in its plot panels."""
    return {'type': 'object', 'properties': properties}


NUMBER, ARRAY = {'type': 'number'}, {'type': 'array', 'items': {'type': 'number'}}
XYZ = {'type': 'object', 'properties': {k: NUMBER for k in 'xyz'}}
SCHEMAS = {
    'pressure_cmd': json_schema({'pressures_kpa': ARRAY}),
    'pressure_state': json_schema({'pressures_kpa': ARRAY, 'setpoints_kpa': ARRAY, 'vented': {'type': 'boolean'},
                                   'status': {'type': 'string'}}),
    'status': json_schema({'controller': {'type': 'string'}, 'solve_time_s': NUMBER, 'step_time_s': NUMBER,
                           'qp_iterations': NUMBER, 'qp_status': {'type': 'string'}, 'tracking_error_m': NUMBER,
                           'cost': NUMBER, 'pose_fresh': {'type': 'boolean'},
                           'reference_fresh': {'type': 'boolean'}}),
    'tracking': json_schema({'tip_mm': XYZ, 'reference_mm': XYZ, 'error_mm': NUMBER}),
}
