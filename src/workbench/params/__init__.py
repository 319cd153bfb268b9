"""Deployed-node parameter schemas and the ROS 2 params YAML round trip.

- :mod:`.schema`: one frozen dataclass per deployed node
  (:class:`PclPreprocessingParams`, :class:`ClusteringParams`, :class:`ProjectionParams`,
  :class:`DetectorV5Params`, :class:`DetectorParams`, :class:`DetectionMatcherParams`,
  :class:`MapLookupParams`, :class:`Tracker2DParams`, :class:`Tracker3DClustersParams`,
  :class:`Tracker3DMatchesParams`),
  its metadata as :class:`ParamSpec` records (:func:`specs`) and validation; the camera of
  ``projection_node`` to and from a :class:`~workbench.camera.CameraModel`.
- :mod:`.rosyaml`: :class:`ParamsFile`, which reads a params file with ROS 2's
  typing rules and edits values in place (byte-identical round trip), built from
  :mod:`.rcl` (scalar typing and formatting by rcl's rules), :mod:`.spans` (YAML
  nodes with their source spans), :mod:`.address` (entries, namespaces and
  wildcards), :mod:`.edits` (span edits) and :mod:`.checks` (the checks against the
  schemas, :class:`Problem`).

A params file is read strictly: a key written twice, a node close to a known node's
name (``clustring_node``) and unknown keys are errors, and a read without a namespace
never takes a node from another robot's namespace
(:meth:`ParamsFile.default_namespace`). ``lenient=True`` on
:meth:`ParamsFile.node_params` and :func:`load_node_params` ignores unknown keys with
an :class:`UnknownKeyWarning`, as the deployed nodes ignore undeclared parameters.
"""

from .checks import UnknownKeyWarning
from .rosyaml import (
    ParamsFile,
    Problem,
    format_value,
    load_node_params,
    parse_ros_value,
    ros_scalar,
)
from .schema import (
    MAP_LOOKUP_THRESHOLD,
    NODE_SCHEMAS,
    ClusteringParams,
    DetectionMatcherParams,
    DetectorParams,
    DetectorV5Params,
    Issue,
    MapLookupParams,
    NodeParams,
    ParamSpec,
    PclPreprocessingParams,
    ProjectionParams,
    Tracker2DParams,
    Tracker3DClustersParams,
    Tracker3DMatchesParams,
    camera_from_projection_params,
    check_value,
    projection_params_from_camera,
    schema_for,
    specs,
    validate,
)

__all__ = [
    "MAP_LOOKUP_THRESHOLD",
    "NODE_SCHEMAS",
    "ClusteringParams",
    "DetectionMatcherParams",
    "DetectorParams",
    "DetectorV5Params",
    "Issue",
    "MapLookupParams",
    "NodeParams",
    "ParamSpec",
    "ParamsFile",
    "PclPreprocessingParams",
    "Problem",
    "ProjectionParams",
    "Tracker2DParams",
    "Tracker3DClustersParams",
    "Tracker3DMatchesParams",
    "UnknownKeyWarning",
    "camera_from_projection_params",
    "check_value",
    "format_value",
    "load_node_params",
    "parse_ros_value",
    "projection_params_from_camera",
    "ros_scalar",
    "schema_for",
    "specs",
    "validate",
]
