"""The ONNX protobuf wire format, read and written without the ``onnx`` package (not a runtime dependency):
enough to count a model's parameters (``count_parameters``) and to build small graphs of a few nodes
(``node``, ``tensor``, ``value_info``, ``model``). Field numbers are those of ``onnx.proto``."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

# --- reading ---------------------------------------------------------------------------------------------------


def read_varint(buf: memoryview, pos: int) -> tuple[int, int]:
    result = shift = 0
    while True:
        b = buf[pos]
        pos += 1
        result |= (b & 0x7F) << shift
        if not b & 0x80:
            return result, pos
        shift += 7


def fields(buf: memoryview, start: int = 0, end: int | None = None):
    """Yield (field number, wire type, value) of one protobuf message; LEN values are (start, end) offsets."""
    pos, end = start, len(buf) if end is None else end
    while pos < end:
        key, pos = read_varint(buf, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = read_varint(buf, pos)
        elif wire == 1:
            value, pos = None, pos + 8
        elif wire == 2:
            n, pos = read_varint(buf, pos)
            value, pos = (pos, pos + n), pos + n
        elif wire == 5:
            value, pos = None, pos + 4
        else:
            raise ValueError(f"unsupported protobuf wire type {wire}")
        yield number, wire, value


def tensor_elements(buf: memoryview, start: int, end: int) -> int:
    dims: list[int] = []
    for number, wire, value in fields(buf, start, end):
        if number == 1:  # TensorProto.dims (int64, packed or not)
            if wire == 0:
                dims.append(value)
            elif wire == 2:
                p, e = value
                while p < e:
                    d, p = read_varint(buf, p)
                    dims.append(d)
    return int(np.prod(dims)) if dims else 1


def count_parameters(path: str | Path) -> int:
    """Sum of initializer elements, read from the ONNX protobuf wire format without the ``onnx`` package
    (ModelProto.graph = 7, GraphProto.initializer = 5, GraphProto.sparse_initializer = 15, TensorProto.dims = 1,
    SparseTensorProto.values = 1)."""
    buf = memoryview(Path(path).read_bytes())
    total = 0
    for number, wire, value in fields(buf):
        if number != 7 or wire != 2:
            continue
        for gnum, gwire, gval in fields(buf, *value):
            if gwire != 2:
                continue
            if gnum == 5:
                total += tensor_elements(buf, *gval)
            elif gnum == 15:
                for snum, swire, sval in fields(buf, *gval):
                    if snum == 1 and swire == 2:
                        total += tensor_elements(buf, *sval)
    return total


# --- writing ---------------------------------------------------------------------------------------------------


def varint(n: int) -> bytes:
    out = bytearray()
    n &= (1 << 64) - 1  # protobuf writes negative int64 as ten bytes of two's complement
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def int_field(field: int, value: int) -> bytes:  # VARINT
    return varint(field << 3) + varint(value)


def len_field(field: int, payload: bytes | str) -> bytes:  # LEN
    data = payload.encode() if isinstance(payload, str) else payload
    return varint(field << 3 | 2) + varint(len(data)) + data


ELEMENT_TYPES = {np.dtype(np.float32): 1, np.dtype(np.uint8): 2, np.dtype(np.int8): 3}


def tensor(name: str, array: np.ndarray) -> bytes:  # TensorProto: dims 1, data_type 2, name 8, raw_data 9
    array = np.asarray(array)  # tobytes() writes C order; a 0-d scale stays 0-d
    return b"".join(int_field(1, d) for d in array.shape) + int_field(2, ELEMENT_TYPES[array.dtype]) + \
        len_field(8, name) + len_field(9, array.astype(array.dtype.newbyteorder("<")).tobytes())


def value_info(name: str, elem: int, shape: Sequence[int]) -> bytes:  # ValueInfoProto -> TypeProto.Tensor
    dims = b"".join(len_field(1, int_field(1, d)) for d in shape)
    return len_field(1, name) + len_field(2, len_field(1, int_field(1, elem) + len_field(2, dims)))


def node(op: str, inputs: Sequence[str], outputs: Sequence[str], pads: Sequence[int] = ()) -> bytes:
    """NodeProto (input 1, output 2, op_type 4, attribute 5), with a ``pads`` attribute (AttributeProto: name 1,
    ints 8, type 20 = INTS) when given."""
    attrs = b""
    if pads:
        attrs = len_field(5, len_field(1, "pads") + b"".join(int_field(8, p) for p in pads) + int_field(20, 7))
    return b"".join(len_field(1, i) for i in inputs) + b"".join(len_field(2, o) for o in outputs) + \
        len_field(4, op) + attrs


def model(nodes: Sequence[bytes], initializers: Sequence[bytes], inputs: Sequence[bytes], outputs: Sequence[bytes],
          name: str = "graph", opset: int = 17, ir_version: int = 8) -> bytes:
    """A serialised ModelProto of one graph (GraphProto: node 1, name 2, initializer 5, input 11, output 12)."""
    graph = b"".join(len_field(1, n) for n in nodes) + len_field(2, name) + \
        b"".join(len_field(5, t) for t in initializers) + b"".join(len_field(11, i) for i in inputs) + \
        b"".join(len_field(12, o) for o in outputs)
    # ModelProto: ir_version 1, producer_name 2, graph 7, opset_import 8 (domain 1, version 2)
    return int_field(1, ir_version) + len_field(2, "tls-assist") + len_field(7, graph) + \
        len_field(8, len_field(1, "") + int_field(2, opset))
