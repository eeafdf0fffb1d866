"""ROS 2 message definitions (``.msg`` text, as ``ros2 bag`` stores them in MCAP schemas).

Each entry of :data:`DEFINITIONS` is the definition of one type followed by those of the
types it uses, separated the way ``rosbag2`` does (a line of 80 ``=`` and ``MSG: pkg/Type``),
so an MCAP reader needs nothing installed. The standard types are those of ROS 2 Humble and
later (``common_interfaces``, ``geometry2``); comments are left out. The one custom type,
``coopmanip_msgs/msg/RobotEstimate``, holds one robot's estimates of the load.
"""

from __future__ import annotations

__all__ = ["DEFINITIONS", "definition"]

_SEP = "=" * 80

_BASE: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "std_msgs/Int32": "int32 data\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/Twist": "Vector3 linear\nVector3 angular\n",
    "geometry_msgs/TwistStamped": "std_msgs/Header header\nTwist twist\n",
    "geometry_msgs/Wrench": "Vector3 force\nVector3 torque\n",
    "geometry_msgs/WrenchStamped": "std_msgs/Header header\nWrench wrench\n",
    "geometry_msgs/Vector3Stamped": "std_msgs/Header header\nVector3 vector\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data\n",
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v\n",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data\n",
    "visualization_msgs/Marker": (
        "int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\n"
        "int32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\n"
        "int32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\n"
        "int32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\n"
        "geometry_msgs/Pose pose\ngeometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\n"
        "builtin_interfaces/Duration lifetime\nbool frame_locked\n"
        "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\n"
        "string texture_resource\nsensor_msgs/CompressedImage texture\n"
        "UVCoordinate[] uv_coordinates\nstring text\nstring mesh_resource\n"
        "MeshFile mesh_file\nbool mesh_use_embedded_materials\n"
    ),
    "visualization_msgs/MarkerArray": "Marker[] markers\n",
    "coopmanip_msgs/RobotEstimate": (
        "# One robot's estimates of the load (Sec. IV-A of the paper); NaN: not estimated\n"
        "# yet. Vectors are planar (z = 0), world frame, SI units.\n"
        "std_msgs/Header header\n"
        "float64 mass          # m_hat, kg\n"
        "float64 inertia       # J_hat about the CoM, kg m^2\n"
        "geometry_msgs/Vector3 z_c     # z_C_hat = p_G - p_C, m\n"
        "geometry_msgs/Vector3 z_i     # z_i_hat = p_Ci - p_G, m\n"
        "geometry_msgs/Vector3 v_c     # v_C_hat, velocity of the CoM, m/s\n"
        "float64 omega         # omega_hat, rad/s\n"
        "int32 phase           # estimator step 0..3 (Steps 1-4), 4 = done\n"
    ),
}

# dependencies of each type (direct), in the order rosbag2 lists them
_DEPS: dict[str, tuple[str, ...]] = {
    "std_msgs/Header": ("builtin_interfaces/Time",),
    "geometry_msgs/Pose": ("geometry_msgs/Point", "geometry_msgs/Quaternion"),
    "geometry_msgs/PoseStamped": ("std_msgs/Header", "geometry_msgs/Pose"),
    "geometry_msgs/Twist": ("geometry_msgs/Vector3",),
    "geometry_msgs/TwistStamped": ("std_msgs/Header", "geometry_msgs/Twist"),
    "geometry_msgs/Wrench": ("geometry_msgs/Vector3",),
    "geometry_msgs/WrenchStamped": ("std_msgs/Header", "geometry_msgs/Wrench"),
    "geometry_msgs/Vector3Stamped": ("std_msgs/Header", "geometry_msgs/Vector3"),
    "geometry_msgs/Transform": ("geometry_msgs/Vector3", "geometry_msgs/Quaternion"),
    "geometry_msgs/TransformStamped": ("std_msgs/Header", "geometry_msgs/Transform"),
    "tf2_msgs/TFMessage": ("geometry_msgs/TransformStamped",),
    "sensor_msgs/CompressedImage": ("std_msgs/Header",),
    "visualization_msgs/Marker": (
        "std_msgs/Header",
        "geometry_msgs/Pose",
        "geometry_msgs/Vector3",
        "std_msgs/ColorRGBA",
        "builtin_interfaces/Duration",
        "geometry_msgs/Point",
        "sensor_msgs/CompressedImage",
        "visualization_msgs/UVCoordinate",
        "visualization_msgs/MeshFile",
    ),
    "visualization_msgs/MarkerArray": ("visualization_msgs/Marker",),
    "coopmanip_msgs/RobotEstimate": ("std_msgs/Header", "geometry_msgs/Vector3"),
}


def _closure(name: str) -> list[str]:
    seen: list[str] = []

    def visit(n: str) -> None:
        for d in _DEPS.get(n, ()):
            if d not in seen and d != name:
                seen.append(d)
                visit(d)

    visit(name)
    return seen


def definition(name: str) -> str:
    """The full schema text of ``name`` (``pkg/msg/Type`` or ``pkg/Type``)."""
    short = name.replace("/msg/", "/")
    if short not in _BASE:
        raise KeyError(f"no ROS 2 message definition for {name!r}")
    parts = [_BASE[short]]
    for dep in _closure(short):
        parts.append(f"{_SEP}\nMSG: {dep}\n{_BASE[dep]}")
    return "".join(parts)


#: schema name (``pkg/msg/Type``, as ``ros2 bag`` writes it) -> full definition text
DEFINITIONS: dict[str, str] = {
    f"{k.split('/')[0]}/msg/{k.split('/')[1]}": definition(k)
    for k in (
        "geometry_msgs/PoseStamped",
        "geometry_msgs/TwistStamped",
        "geometry_msgs/WrenchStamped",
        "geometry_msgs/Vector3Stamped",
        "tf2_msgs/TFMessage",
        "visualization_msgs/MarkerArray",
        "std_msgs/Int32",
        "coopmanip_msgs/RobotEstimate",
    )
}
