"""Objectron's annotation schema as protobuf message classes, built at run time (no protoc step).

Written here from the field definitions Objectron publishes in its ``objectron/schema`` folder
(google-research-datasets/Objectron, master as of 2021: ``object.proto`` and
``annotation_data.proto`` in proto3, package ``xeno.pursuit.proto``; ``a_r_capture_metadata.proto``
in proto2, package ``research.compvideo.arcapture``). Names, field numbers, types, labels and
packing are theirs, so a file we write parses with their generated ``*_pb2`` classes and theirs
with ours. Only what an annotation file holds is declared: ``KeyPoint`` and ``Object`` (not
``Edge`` / ``Skeleton``), ``ARCamera`` with its enums and ``EulerAngles`` (not the rest of the
capture metadata), and all of ``annotation_data.proto``.

``objectron_classes()`` returns ``{"Sequence": cls, "FrameAnnotation": cls, ...}`` from a private
descriptor pool (nothing is registered in protobuf's default pool).
"""
from __future__ import annotations

import functools
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

_F = "float"
# (name, number, type, label, type_name or None); label "opt" / "rep"
_Field = tuple[str, int, str, str, str | None]

_OBJECT_PKG = "xeno.pursuit.proto"
_AR_PKG = "research.compvideo.arcapture"


def _file(name: str, package: str, syntax: str, messages: list[tuple[str, list[_Field], list[tuple[str, list[str]]],
                                                                     list[Any]]],
          deps: list[str] | None = None) -> Any:

    fd = descriptor_pb2.FileDescriptorProto(name=name, package=package, syntax=syntax)
    fd.dependency.extend(deps or [])
    types = {"float": descriptor_pb2.FieldDescriptorProto.TYPE_FLOAT,
             "double": descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
             "int32": descriptor_pb2.FieldDescriptorProto.TYPE_INT32,
             "string": descriptor_pb2.FieldDescriptorProto.TYPE_STRING,
             "bool": descriptor_pb2.FieldDescriptorProto.TYPE_BOOL,
             "message": descriptor_pb2.FieldDescriptorProto.TYPE_MESSAGE,
             "enum": descriptor_pb2.FieldDescriptorProto.TYPE_ENUM}

    def fill(msg: Any, fields: list[_Field], enums: list[tuple[str, list[str]]], nested: list[Any]) -> None:
        for ename, values in enums:
            en = msg.enum_type.add(name=ename)
            for i, v in enumerate(values):
                en.value.add(name=v, number=i)
        for sub in nested:
            fill(msg.nested_type.add(name=sub[0]), sub[1], sub[2], sub[3])
        for fname, number, ftype, label, type_name in fields:
            f = msg.field.add(name=fname, number=number, type=types[ftype])
            f.label = (descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED if label == "rep"
                       else descriptor_pb2.FieldDescriptorProto.LABEL_OPTIONAL)
            if type_name:
                f.type_name = type_name
            if syntax == "proto2" and label == "rep" and ftype in ("float", "int32"):
                f.options.packed = True           # [packed = true] in the published proto2 file
            if syntax == "proto2" and fname == "tracking_state":
                f.default_value = "UNAVAILABLE"
            if syntax == "proto2" and fname == "tracking_state_reason":
                f.default_value = "NONE"

    for mname, fields, enums, nested in messages:
        fill(fd.message_type.add(name=mname), fields, enums, nested)
    return fd


def _object_file() -> Any:
    p = "." + _OBJECT_PKG
    return _file("object.proto", _OBJECT_PKG, "proto3", [
        ("KeyPoint", [("x", 1, _F, "opt", None), ("y", 2, _F, "opt", None), ("z", 3, _F, "opt", None),
                      ("confidence_radius", 4, _F, "opt", None), ("name", 5, "string", "opt", None),
                      ("hidden", 6, "bool", "opt", None)], [], []),
        ("Object", [("id", 1, "int32", "opt", None), ("category", 2, "string", "opt", None),
                    ("type", 3, "enum", "opt", p + ".Object.Type"), ("rotation", 4, _F, "rep", None),
                    ("translation", 5, _F, "rep", None), ("scale", 6, _F, "rep", None),
                    ("keypoints", 7, "message", "rep", p + ".KeyPoint"),
                    ("method", 8, "enum", "opt", p + ".Object.Method")],
         [("Type", ["UNDEFINED_TYPE", "BOUNDING_BOX", "SKELETON", "MESH"]),
          ("Method", ["UNKNOWN_METHOD", "ANNOTATION", "AUGMENTATION"])], []),
    ])


def _ar_file() -> Any:
    p = "." + _AR_PKG + ".ARCamera"
    return _file("a_r_capture_metadata.proto", _AR_PKG, "proto2", [
        ("ARCamera", [("tracking_state", 1, "enum", "opt", p + ".TrackingState"),
                      ("tracking_state_reason", 2, "enum", "opt", p + ".TrackingStateReason"),
                      ("transform", 3, _F, "rep", None),
                      ("euler_angles", 4, "message", "opt", p + ".EulerAngles"),
                      ("image_resolution_width", 5, "int32", "opt", None),
                      ("image_resolution_height", 6, "int32", "opt", None),
                      ("intrinsics", 7, _F, "rep", None), ("projection_matrix", 8, _F, "rep", None),
                      ("view_matrix", 9, _F, "rep", None)],
         [("TrackingState", ["UNDEFINED_TRACKING_STATE", "UNAVAILABLE", "LIMITED", "NORMAL"]),
          ("TrackingStateReason", ["UNDEFINED_TRACKING_STATE_REASON", "NONE", "INITIALIZING", "EXCESSIVE_MOTION",
                                   "INSUFFICIENT_FEATURES", "RELOCALIZING"])],
         [("EulerAngles", [("roll", 1, _F, "opt", None), ("pitch", 2, _F, "opt", None), ("yaw", 3, _F, "opt", None)],
           [], [])]),
    ])


def _annotation_file() -> Any:
    p = "." + _OBJECT_PKG
    return _file("annotation_data.proto", _OBJECT_PKG, "proto3", [
        ("NormalizedPoint2D", [("x", 1, _F, "opt", None), ("y", 2, _F, "opt", None), ("depth", 3, _F, "opt", None)],
         [], []),
        ("Point3D", [("x", 1, _F, "opt", None), ("y", 2, _F, "opt", None), ("z", 3, _F, "opt", None)], [], []),
        ("AnnotatedKeyPoint", [("id", 1, "int32", "opt", None), ("point_3d", 2, "message", "opt", p + ".Point3D"),
                               ("point_2d", 3, "message", "opt", p + ".NormalizedPoint2D")], [], []),
        ("ObjectAnnotation", [("object_id", 1, "int32", "opt", None),
                              ("keypoints", 2, "message", "rep", p + ".AnnotatedKeyPoint"),
                              ("visibility", 3, _F, "opt", None)], [], []),
        ("FrameAnnotation", [("frame_id", 1, "int32", "opt", None),
                             ("annotations", 2, "message", "rep", p + ".ObjectAnnotation"),
                             ("camera", 3, "message", "opt", "." + _AR_PKG + ".ARCamera"),
                             ("timestamp", 4, "double", "opt", None), ("plane_center", 5, _F, "rep", None),
                             ("plane_normal", 6, _F, "rep", None)], [], []),
        ("Sequence", [("objects", 1, "message", "rep", p + ".Object"),
                      ("frame_annotations", 2, "message", "rep", p + ".FrameAnnotation")], [], []),
    ], deps=["a_r_capture_metadata.proto", "object.proto"])


@functools.cache
def objectron_classes() -> dict[str, Any]:
    """The message classes by short name: KeyPoint, Object, ARCamera, NormalizedPoint2D, Point3D,
    AnnotatedKeyPoint, ObjectAnnotation, FrameAnnotation, Sequence."""

    pool = descriptor_pool.DescriptorPool()
    for fd in (_object_file(), _ar_file(), _annotation_file()):
        pool.Add(fd)
    out: dict[str, Any] = {}
    for full in ("xeno.pursuit.proto.KeyPoint", "xeno.pursuit.proto.Object",
                 "research.compvideo.arcapture.ARCamera", "xeno.pursuit.proto.NormalizedPoint2D",
                 "xeno.pursuit.proto.Point3D", "xeno.pursuit.proto.AnnotatedKeyPoint",
                 "xeno.pursuit.proto.ObjectAnnotation", "xeno.pursuit.proto.FrameAnnotation",
                 "xeno.pursuit.proto.Sequence"):
        out[full.rsplit(".", 1)[1]] = message_factory.GetMessageClass(pool.FindMessageTypeByName(full))
    return out
