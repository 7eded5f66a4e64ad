"""Prints the layouts of the balance_client package's ctypes structures as the Rust side prints
its own (`balance_client::wire_layout::all_json`): a JSON array, one object per type with its
name, iceoryx2 type name, size, alignment and every field's name, offset, size and alignment.
Everything is read from ctypes itself (`sizeof`, `alignment`, the field descriptors), never
restated, so what is printed is what the package puts into shared memory.

With `--codes`: the wire's code enumerations instead, `{"Mode": {"Disarmed": 0, ...}, ...}`,
with Rust's variant names. With `--qos`: every service QoS of the package,
`{"STATE": {"max_publishers": 1, ...}, ...}`.

tests/tests/python_driver.rs compares both with the Rust side's, type by type and field by
field.
"""

import ctypes
import json
import sys

from balance_client import messages
from balance_client.ipc import qos


def type_layout(cls):
    fields = []
    for name, field_type in cls._fields_:
        descriptor = getattr(cls, name)
        fields.append(
            {
                "name": name,
                "offset": descriptor.offset,
                "size": descriptor.size,
                "align": ctypes.alignment(field_type),
            }
        )
    return {
        "name": cls.__name__,
        "type_name": cls.type_name(),
        "size": ctypes.sizeof(cls),
        "align": ctypes.alignment(cls),
        "fields": fields,
    }


def codes():
    return {
        enum.__name__: {messages.wire_name(m): int(m) for m in enum}
        for enum in messages.CODE_ENUMS
    }


def qos_settings():
    return {
        name: dict(value._asdict())
        for name, value in vars(qos).items()
        if not name.startswith("_") and hasattr(value, "_asdict")
    }


def main(argv):
    if argv == ["--codes"]:
        json.dump(codes(), sys.stdout)
    elif argv == ["--qos"]:
        json.dump(qos_settings(), sys.stdout)
    elif not argv:
        json.dump([type_layout(t) for t in messages.WIRE_TYPES], sys.stdout)
    else:
        sys.exit("usage: print_layouts.py [--codes | --qos]")
    sys.stdout.write("\n")


if __name__ == "__main__":
    main(sys.argv[1:])
