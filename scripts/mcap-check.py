#!/usr/bin/env python3
"""An MCAP reader independent of Sightline's Rust code: reads a recording with the `mcap`
Python package and decodes every message by its channel's schema.

- `flatbuffer` channels: the schema must be a binary FlatBuffers schema (`.bfbs`, schema
  encoding `flatbuffer`) whose root table is the schema's name. Every message is decoded
  through that schema's reflection: its file identifier must be the schema's, and every
  field is read and bounds-checked (tables, vtables, strings as UTF-8, vectors, structs,
  enums against their declared values, required fields present). The Python `flatbuffers`
  package has no reflection reader, so the `.bfbs` (itself a FlatBuffer of
  `reflection.fbs`) is read by the same bounds-checked walker; the package checks the
  identifiers.
- `protobuf` channels (Foxglove's well-known schemas): the schema encoding must be
  `protobuf`; each message is parsed with `google.protobuf` when it is installed, else
  only counted (said so in the output).
- `json` channels: each message must be a JSON document.

Prints the channels, their schemas and message counts, and the summary's statistics
(which must be there, and agree with the messages read). Exits 1 on any message it cannot
decode, a missing summary, or an `--expect-topic` with no message; 2 on bad arguments or a
file that is no MCAP.

    python3 scripts/mcap-check.py run.mcap --expect-topic sightline/camera/wrist/depth
"""

import argparse
import json
import struct
import sys

try:
    from mcap.reader import make_reader
except ImportError:  # pragma: no cover - said plainly, exit 2
    print("mcap-check: the `mcap` Python package is not installed (pip install mcap)", file=sys.stderr)
    sys.exit(2)
try:
    import flatbuffers.util as fb_util
except ImportError:  # pragma: no cover
    print(
        "mcap-check: the `flatbuffers` Python package is not installed (pip install flatbuffers)",
        file=sys.stderr,
    )
    sys.exit(2)

try:
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    HAVE_PROTOBUF = True
except ImportError:
    HAVE_PROTOBUF = False


class DecodeError(Exception):
    pass


# reflection.fbs's BaseType.
NONE, UTYPE, BOOL, BYTE, UBYTE, SHORT, USHORT, INT, UINT, LONG, ULONG, FLOAT, DOUBLE = range(13)
STRING, VECTOR, OBJ, UNION, ARRAY, VECTOR64 = range(13, 19)
SCALAR = {
    UTYPE: "<B",
    BOOL: "<B",
    BYTE: "<b",
    UBYTE: "<B",
    SHORT: "<h",
    USHORT: "<H",
    INT: "<i",
    UINT: "<I",
    LONG: "<q",
    ULONG: "<Q",
    FLOAT: "<f",
    DOUBLE: "<d",
}
MAX_DEPTH = 64


class Buf:
    """A byte buffer read with every offset checked."""

    def __init__(self, data):
        self.data = bytes(data)

    def scalar(self, fmt, at):
        size = struct.calcsize(fmt)
        if at < 0 or at + size > len(self.data):
            raise DecodeError(f"a {size}-byte value at byte {at} is outside the {len(self.data)}-byte buffer")
        return struct.unpack_from(fmt, self.data, at)[0]

    def u8(self, at):
        return self.scalar("<B", at)

    def u16(self, at):
        return self.scalar("<H", at)

    def u32(self, at):
        return self.scalar("<I", at)

    def i32(self, at):
        return self.scalar("<i", at)

    def deref(self, at):
        """The position a uoffset stored at `at` points to."""
        return at + self.u32(at)

    def root(self):
        return Table(self, self.deref(0))

    def string(self, at):
        pos = self.deref(at)
        n = self.u32(pos)
        start = pos + 4
        if start + n + 1 > len(self.data):
            raise DecodeError(f"a string of {n} bytes at byte {pos} runs past the buffer")
        if self.data[start + n] != 0:
            raise DecodeError(f"the string at byte {pos} has no terminating zero")
        try:
            return self.data[start : start + n].decode("utf-8")
        except UnicodeDecodeError as e:
            raise DecodeError(f"the string at byte {pos} is not UTF-8: {e}") from None

    def vector(self, at, element_size):
        """(start, length) of the vector whose uoffset is stored at `at`."""
        pos = self.deref(at)
        n = self.u32(pos)
        start = pos + 4
        if start + n * element_size > len(self.data):
            raise DecodeError(f"a vector of {n} x {element_size} bytes at byte {pos} runs past the buffer")
        return start, n


class Table:
    def __init__(self, buf, pos):
        self.buf = buf
        self.pos = pos
        vtable = pos - buf.i32(pos)
        self.vtable = vtable
        self.vtable_len = buf.u16(vtable)
        self.object_len = buf.u16(vtable + 2)
        if self.vtable_len < 4 or self.vtable_len % 2:
            raise DecodeError(f"the table at byte {pos} has a malformed vtable (length {self.vtable_len})")
        if vtable + self.vtable_len > len(buf.data) or pos + self.object_len > len(buf.data):
            raise DecodeError(f"the table at byte {pos} runs past the buffer")

    def field(self, slot):
        """The position of field `slot` (its id), or None when absent."""
        entry = 4 + 2 * slot
        if entry >= self.vtable_len:
            return None
        off = self.buf.u16(self.vtable + entry)
        if off == 0:
            return None
        if off + 1 > self.object_len:
            raise DecodeError(f"field {slot} of the table at byte {self.pos} is outside the table")
        return self.pos + off

    # Reading the reflection schema itself.
    def get(self, slot, fmt, default):
        at = self.field(slot)
        return default if at is None else self.buf.scalar(fmt, at)

    def get_string(self, slot):
        at = self.field(slot)
        return None if at is None else self.buf.string(at)

    def get_table(self, slot):
        at = self.field(slot)
        return None if at is None else Table(self.buf, self.buf.deref(at))

    def get_tables(self, slot):
        at = self.field(slot)
        if at is None:
            return []
        start, n = self.buf.vector(at, 4)
        return [Table(self.buf, self.buf.deref(start + 4 * i)) for i in range(n)]


class Type:
    def __init__(self, t):
        self.base = t.get(0, "<b", NONE)
        self.element = t.get(1, "<b", NONE)
        self.index = t.get(2, "<i", -1)
        self.fixed_length = t.get(3, "<H", 0)
        self.base_size = t.get(4, "<I", 4)
        self.element_size = t.get(5, "<I", 0)


class Field:
    def __init__(self, t):
        self.name = t.get_string(0)
        type_table = t.get_table(1)
        if type_table is None:
            raise DecodeError(f"field {self.name!r} of the schema has no type")
        self.type = Type(type_table)
        self.id = t.get(2, "<H", 0)
        self.offset = t.get(3, "<H", 0)
        self.default_integer = t.get(4, "<q", 0)
        self.default_real = t.get(5, "<d", 0.0)
        self.deprecated = bool(t.get(6, "<B", 0))
        self.required = bool(t.get(7, "<B", 0))
        self.optional = bool(t.get(11, "<B", 0))


class Object:
    def __init__(self, t):
        self.name = t.get_string(0)
        self.fields = sorted((Field(f) for f in t.get_tables(1)), key=lambda f: f.id)
        self.is_struct = bool(t.get(2, "<B", 0))
        self.bytesize = t.get(4, "<i", 0)


class Enum:
    def __init__(self, t):
        self.name = t.get_string(0)
        self.values = {}
        self.union_types = {}
        for v in t.get_tables(1):
            value = v.get(1, "<q", 0)
            self.values[value] = v.get_string(0)
            union_type = v.get_table(3)
            if union_type is not None:
                self.union_types[value] = Type(union_type)
        self.is_union = bool(t.get(2, "<B", 0))


class Schema:
    """A binary FlatBuffers schema (`reflection.Schema`, file identifier BFBS)."""

    def __init__(self, data):
        if not fb_util.BufferHasIdentifier(data, 0, b"BFBS"):
            raise DecodeError("the schema is not a binary FlatBuffers schema (no BFBS identifier)")
        root = Buf(data).root()
        self.objects = [Object(o) for o in root.get_tables(0)]
        self.enums = [Enum(e) for e in root.get_tables(1)]
        self.file_ident = root.get_string(2) or ""
        root_table = root.get_table(4)
        if root_table is None:
            raise DecodeError("the schema names no root table")
        name = root_table.get_string(0)
        matches = [o for o in self.objects if o.name == name]
        if not matches:
            raise DecodeError(f"the schema's root table {name!r} is not among its objects")
        self.root = matches[0]

    def decode(self, data):
        """The message as Python values; DecodeError if it does not fit the schema."""
        if self.file_ident:
            if not fb_util.BufferHasIdentifier(data, 0, self.file_ident.encode()):
                found = bytes(data[4:8])
                raise DecodeError(f"file identifier {found!r}, the schema's is {self.file_ident!r}")
        buf = Buf(data)
        return self.table(buf.root(), self.root, 0)

    def enum_value(self, type_, value, where):
        if 0 <= type_.index < len(self.enums):
            enum = self.enums[type_.index]
            if value not in enum.values:
                raise DecodeError(f"{where}: {value} is no value of enum {enum.name}")
            return enum.values[value]
        return value

    def table(self, table, obj, depth):
        if depth > MAX_DEPTH:
            raise DecodeError("tables nested too deep")
        out = {}
        for f in obj.fields:
            if f.deprecated:
                continue
            where = f"{obj.name}.{f.name}"
            at = table.field(f.id)
            if at is None:
                if f.required:
                    raise DecodeError(f"{where} is required and absent")
                # An absent scalar reads as its default (an optional one as none).
                if f.type.base in SCALAR and f.type.base != UTYPE and not f.optional:
                    if f.type.base in (FLOAT, DOUBLE):
                        out[f.name] = f.default_real
                    elif f.type.base == BOOL:
                        out[f.name] = bool(f.default_integer)
                    else:
                        out[f.name] = self.enum_value(f.type, f.default_integer, where)
                continue
            out[f.name] = self.value(table, at, f, depth, where)
        return out

    def value(self, table, at, f, depth, where):
        t = f.type
        buf = table.buf
        if t.base in SCALAR:
            value = buf.scalar(SCALAR[t.base], at)
            if t.base == UTYPE:
                return value
            return self.enum_value(t, value, where)
        if t.base == STRING:
            return buf.string(at)
        if t.base == OBJ:
            obj = self.objects[t.index]
            if obj.is_struct:
                return self.struct(buf, at, obj, depth + 1)
            return self.table(Table(buf, buf.deref(at)), obj, depth + 1)
        if t.base == UNION:
            return self.union(table, at, f, depth, where)
        if t.base in (VECTOR, VECTOR64):
            return self.vector(buf, at, t, depth, where)
        raise DecodeError(f"{where}: base type {t.base} is not read by this checker")

    def union(self, table, at, f, depth, where):
        # The union's type is the field before it (id - 1), a UType.
        type_at = table.field(f.id - 1)
        if type_at is None:
            raise DecodeError(f"{where}: a union value without its type")
        tag = table.buf.u8(type_at)
        enum = self.enums[f.type.index]
        member = enum.union_types.get(tag)
        if member is None or not (0 <= member.index < len(self.objects)):
            raise DecodeError(f"{where}: union type {tag} is not a member of {enum.name}")
        obj = self.objects[member.index]
        return {enum.values.get(tag, str(tag)): self.table(Table(table.buf, table.buf.deref(at)), obj, depth + 1)}

    def element_size(self, t):
        if t.element in SCALAR:
            return struct.calcsize(SCALAR[t.element])
        if t.element == OBJ and self.objects[t.index].is_struct:
            return self.objects[t.index].bytesize
        return 4

    def vector(self, buf, at, t, depth, where):
        size = self.element_size(t)
        start, n = buf.vector(at, size)
        if t.element in (UBYTE, BYTE) and t.index < 0:
            return bytes(buf.data[start : start + n])
        out = []
        for i in range(n):
            e = start + i * size
            w = f"{where}[{i}]"
            if t.element in SCALAR:
                out.append(self.enum_value(t, buf.scalar(SCALAR[t.element], e), w))
            elif t.element == STRING:
                out.append(buf.string(e))
            elif t.element == OBJ:
                obj = self.objects[t.index]
                if obj.is_struct:
                    out.append(self.struct(buf, e, obj, depth + 1))
                else:
                    out.append(self.table(Table(buf, buf.deref(e)), obj, depth + 1))
            else:
                raise DecodeError(f"{w}: vector element type {t.element} is not read by this checker")
        return out

    def struct(self, buf, at, obj, depth):
        if depth > MAX_DEPTH:
            raise DecodeError("structs nested too deep")
        if at + obj.bytesize > len(buf.data):
            raise DecodeError(f"struct {obj.name} at byte {at} runs past the buffer")
        out = {}
        for f in obj.fields:
            t = f.type
            p = at + f.offset
            where = f"{obj.name}.{f.name}"
            if t.base in SCALAR:
                out[f.name] = self.enum_value(t, buf.scalar(SCALAR[t.base], p), where)
            elif t.base == OBJ:
                out[f.name] = self.struct(buf, p, self.objects[t.index], depth + 1)
            elif t.base == ARRAY:
                size = self.element_size(t)
                items = []
                for i in range(t.fixed_length):
                    e = p + i * size
                    if t.element in SCALAR:
                        items.append(buf.scalar(SCALAR[t.element], e))
                    elif t.element == OBJ:
                        items.append(self.struct(buf, e, self.objects[t.index], depth + 1))
                    else:
                        raise DecodeError(f"{where}: array element type {t.element} is not read")
                out[f.name] = items
            else:
                raise DecodeError(f"{where}: struct field type {t.base} is not read by this checker")
        return out


def protobuf_class(schema):
    """The message class of a protobuf schema (a FileDescriptorSet), or None without
    google.protobuf."""
    if not HAVE_PROTOBUF:
        return None
    files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    descriptor = pool.FindMessageTypeByName(schema.name)
    if hasattr(message_factory, "GetMessageClass"):
        return message_factory.GetMessageClass(descriptor)
    return message_factory.MessageFactory(pool).GetPrototype(descriptor)  # older protobuf


def summarize_value(v, depth=0):
    """A message for printing: long byte strings and vectors shortened."""
    if isinstance(v, bytes):
        return f"<{len(v)} bytes>"
    if isinstance(v, dict):
        return {k: summarize_value(x, depth + 1) for k, x in v.items()}
    if isinstance(v, list):
        if len(v) > 8:
            return [summarize_value(x, depth + 1) for x in v[:8]] + [f"... {len(v)} in all"]
        return [summarize_value(x, depth + 1) for x in v]
    return v


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", help="the MCAP file")
    parser.add_argument(
        "--expect-topic",
        action="append",
        default=[],
        metavar="TOPIC",
        help="fail unless TOPIC has at least one message (repeatable)",
    )
    parser.add_argument(
        "--show",
        action="append",
        default=[],
        metavar="TOPIC",
        help="print TOPIC's first decoded message (repeatable)",
    )
    args = parser.parse_args()

    try:
        stream = open(args.file, "rb")
    except OSError as e:
        print(f"mcap-check: {args.file}: {e}", file=sys.stderr)
        return 2
    failures = []
    with stream:
        try:
            reader = make_reader(stream)
            summary = reader.get_summary()
        except Exception as e:  # the mcap package raises several kinds
            print(f"mcap-check: {args.file}: not a readable MCAP file: {e}", file=sys.stderr)
            return 2
        if summary is None or summary.statistics is None:
            failures.append("the file has no summary with statistics")
        elif not summary.chunk_indexes:
            failures.append("the file's summary has no chunk index")

        decoders = {}  # schema id -> (kind, decoder or error)
        counts = {}  # channel id -> [messages, decoded, errors]
        shown = set()
        channels = {}
        errors_printed = 0
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                channels[channel.id] = (channel, schema)
                c = counts.setdefault(channel.id, [0, 0, 0])
                c[0] += 1
                key = schema.id if schema is not None else None
                if key not in decoders:
                    decoders[key] = make_decoder(channel, schema)
                kind, decoder = decoders[key]
                try:
                    if kind == "error":
                        raise DecodeError(decoder)
                    if kind == "flatbuffer":
                        value = decoder.decode(message.data)
                    elif kind == "protobuf":
                        value = decoder.FromString(message.data) if decoder is not None else None
                    elif kind == "json":
                        value = json.loads(message.data)
                    else:
                        raise DecodeError(f"message encoding {channel.message_encoding!r} is not checked")
                    if decoder is not None or kind != "protobuf":
                        c[1] += 1
                    if channel.topic in args.show and channel.topic not in shown:
                        shown.add(channel.topic)
                        print(f"{channel.topic} at {message.log_time} ns:")
                        if kind == "protobuf":
                            print(value)
                        else:
                            print(json.dumps(summarize_value(value), indent=2, default=str))
                except Exception as e:  # a decoder's own exceptions too
                    c[2] += 1
                    if errors_printed < 20:
                        errors_printed += 1
                        print(
                            f"mcap-check: {channel.topic} message {message.sequence} at {message.log_time} ns: {e}",
                            file=sys.stderr,
                        )
        except Exception as e:
            failures.append(f"reading the messages: {e}")

    if summary is not None:
        for channel in summary.channels.values():
            channels.setdefault(channel.id, (channel, summary.schemas.get(channel.schema_id)))
    total = sum(c[0] for c in counts.values())
    print(f"{args.file}: {total} messages on {len(channels)} channels")
    width = max((len(ch.topic) for ch, _ in channels.values()), default=0)
    for cid, (channel, schema) in sorted(channels.items(), key=lambda kv: kv[1][0].topic):
        n, decoded, bad = counts.get(cid, [0, 0, 0])
        schema_text = f"{schema.name} ({schema.encoding}, {len(schema.data)} bytes)" if schema else "no schema"
        note = ""
        if channel.message_encoding == "protobuf" and not HAVE_PROTOBUF:
            note = "  [counted only: google.protobuf is not installed]"
        print(
            f"  {channel.topic:<{width}}  {n:>8} messages  {decoded:>8} decoded  "
            f"{channel.message_encoding:<10}  {schema_text}{note}"
        )
        if bad:
            failures.append(f"{channel.topic}: {bad} of {n} messages do not decode")
    if summary is not None and summary.statistics is not None:
        s = summary.statistics
        print(
            f"statistics: {s.message_count} messages, {s.channel_count} channels, "
            f"{s.schema_count} schemas, {s.chunk_count} chunks, {s.metadata_count} metadata, "
            f"log time {s.message_start_time} .. {s.message_end_time} ns"
        )
        if s.message_count != total:
            failures.append(f"the statistics count {s.message_count} messages, the file holds {total}")
        for cid, n in s.channel_message_counts.items():
            if counts.get(cid, [0])[0] != n:
                failures.append(
                    f"the statistics count {n} messages on channel {cid}, the file holds {counts.get(cid, [0])[0]}"
                )
        compressions = sorted({c.compression or "none" for c in summary.chunk_indexes})
        print(f"chunks: {len(summary.chunk_indexes)} ({', '.join(compressions)})")
        if summary.metadata_indexes:
            print("metadata: " + ", ".join(sorted({m.name for m in summary.metadata_indexes})))
    by_topic = {}
    for cid, (channel, _) in channels.items():
        by_topic[channel.topic] = by_topic.get(channel.topic, 0) + counts.get(cid, [0])[0]
    for topic in args.expect_topic:
        if by_topic.get(topic, 0) == 0:
            failures.append(f"expected messages on {topic}, found none")
    for f in failures:
        print(f"mcap-check: FAIL: {f}", file=sys.stderr)
    if failures:
        return 1
    print("mcap-check: every message decoded")
    return 0


def make_decoder(channel, schema):
    """(kind, decoder) for a channel: 'flatbuffer' with a Schema, 'protobuf' with a
    message class (or None: counted only), 'json', or 'error' with why."""
    encoding = channel.message_encoding
    try:
        if encoding == "flatbuffer":
            if schema is None:
                return ("error", "a flatbuffer channel without a schema")
            if schema.encoding != "flatbuffer":
                return ("error", f"a flatbuffer channel's schema encoding is {schema.encoding!r}")
            decoded = Schema(schema.data)
            if decoded.root.name != schema.name:
                return ("error", f"the schema is named {schema.name!r}, its root table is {decoded.root.name!r}")
            return ("flatbuffer", decoded)
        if encoding == "protobuf":
            if schema is None or schema.encoding != "protobuf":
                return ("error", "a protobuf channel whose schema encoding is not protobuf")
            return ("protobuf", protobuf_class(schema))
        if encoding == "json":
            return ("json", None)
        return ("error", f"message encoding {encoding!r} is not checked")
    except Exception as e:
        return ("error", f"the schema {getattr(schema, 'name', '?')!r} does not read: {e}")


if __name__ == "__main__":
    sys.exit(main())
