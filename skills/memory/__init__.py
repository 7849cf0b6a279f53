"""The demonstration bank: schema, HDF5 files per demo, validation, and parts with skill labels."""

from skills.memory.bank import Bank
from skills.memory.demo_file import DemoHeader, read_demo, read_header, validate_demo_file, write_demo
from skills.memory.errors import BankError
from skills.memory.parts import PARTITIONS, Part, partition, partition_names, skill_sequence
from skills.memory.schema import (
    GRIPPER_ACTIONS,
    KEYFRAME_KINDS,
    SCHEMA_VERSION,
    Demonstration,
    FieldError,
    Keyframe,
)

__all__ = [
    "Bank",
    "BankError",
    "DemoHeader",
    "Demonstration",
    "FieldError",
    "GRIPPER_ACTIONS",
    "KEYFRAME_KINDS",
    "Keyframe",
    "PARTITIONS",
    "Part",
    "SCHEMA_VERSION",
    "partition",
    "partition_names",
    "read_demo",
    "read_header",
    "skill_sequence",
    "validate_demo_file",
    "write_demo",
]
