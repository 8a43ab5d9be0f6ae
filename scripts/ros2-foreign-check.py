#!/usr/bin/env python3
"""An independent check of what Sightline puts on a ROS 2 topic, with other people's code:
`eclipse-zenoh` (1.x, the Python binding of the Zenoh that rmw_zenoh uses) and `rosbags`
(its ROS 2 Jazzy type store: CDR and RIHS01 hashes).

    pip install eclipse-zenoh==1.10.2 rosbags==0.11.9
    python3 scripts/ros2-foreign-check.py -e tcp/127.0.0.1:7447 --topic /joint_states

It opens a Zenoh session connecting to the endpoint, subscribes to the topic's rmw_zenoh
data keys (`<domain>/<topic>/*/*`), and for each sample checks

- the key: `<pkg>::msg::dds_::<Name>_` and the RIHS01 hash rosbags computes for --type;
- the payload: rosbags decodes it, and re-encodes it to the same bytes;
- the attachment: it is exactly zenoh-cpp's serialisation of (int64 sequence number, int64
  source timestamp, 16-byte GID), which rmw_zenoh writes as
  `z_serialize((Int64(seq), Int64(ts), gid))` (33 bytes: i64 LE, i64 LE, LEB128 length 16,
  the GID); sequence numbers start at 1 and rise per GID, the timestamp is within an hour of
  this machine's clock;

and then that a publisher's liveliness token for the topic, type and hash is on the graph
(what `ros2 topic list` reads), and — if the `xxhash` package is present — that the samples'
GID is the XXH3-128 of that token, as rmw_zenoh derives it.

It prints what it checked. Exit status: 0 when --count samples passed every check, 1 on any
mismatch, 3 when fewer than --count samples arrived within --timeout-s (2: bad arguments).
"""
import argparse
import json
import queue
import sys
import time

try:
    import zenoh
    from zenoh.ext import Int64, z_deserialize, z_serialize
    from rosbags.typesys import Stores, get_typestore
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"ros2-foreign-check: needs eclipse-zenoh and rosbags ({e})", file=sys.stderr)
    sys.exit(2)

HOUR_NS = 3600 * 1_000_000_000


def dds_name(typename):
    package, _, name = typename.partition("/msg/")
    return f"{package}::msg::dds_::{name}_"


def open_session(endpoints):
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("connect/endpoints", json.dumps(endpoints))
    config.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(config)


class Checker:
    def __init__(self, typename, typestore):
        self.typename = typename
        self.ts = typestore
        self.dds = dds_name(typename)
        self.hash = typestore.hash_rihs01(typename)
        self.mismatches = []
        self.passed = 0
        self.last_seq = {}
        self.gids = set()

    def fail(self, what):
        self.mismatches.append(what)
        print(f"  MISMATCH: {what}")

    def check(self, sample):
        key = str(sample.key_expr)
        print(f"sample on {key}")
        before = len(self.mismatches)
        chunks = key.split("/")
        if chunks[-2:] != [self.dds, self.hash]:
            self.fail(f"key names {chunks[-2:]}, rosbags says {[self.dds, self.hash]}")
        else:
            print(f"  key: type {self.dds}, hash {self.hash} (rosbags') ok")

        payload = sample.payload.to_bytes()
        try:
            message = self.ts.deserialize_cdr(payload, self.typename)
        except Exception as e:  # rosbags raises several kinds
            self.fail(f"rosbags cannot decode the {len(payload)}-byte payload: {e}")
        else:
            again = bytes(self.ts.serialize_cdr(message, self.typename))
            if again != payload:
                self.fail(
                    f"rosbags re-encodes the payload to other bytes:\n    got  {payload.hex()}\n"
                    f"    rosbags {again.hex()}"
                )
            else:
                text = repr(message)
                print(f"  payload: {len(payload)} bytes, rosbags decodes and re-encodes it "
                      f"bit for bit: {text[:160]}{'...' if len(text) > 160 else ''}")

        attachment = sample.attachment
        if attachment is None:
            self.fail("no attachment (rmw_zenoh drops such samples)")
        else:
            raw = attachment.to_bytes()
            try:
                seq, stamp, gid = z_deserialize(tuple[Int64, Int64, bytes], attachment)
            except Exception as e:
                self.fail(f"attachment {raw.hex()} is not (Int64, Int64, bytes): {e}")
            else:
                seq, stamp, gid = int(seq), int(stamp), bytes(gid)
                expected = z_serialize((Int64(seq), Int64(stamp), gid)).to_bytes()
                now = time.time_ns()
                if raw != expected or len(gid) != 16:
                    self.fail(
                        f"attachment {raw.hex()} ({len(raw)} bytes) is not "
                        f"z_serialize((Int64, Int64, 16 bytes)) = {expected.hex()}"
                    )
                elif seq < 1 or seq <= self.last_seq.get(gid, 0):
                    self.fail(f"sequence number {seq} after {self.last_seq.get(gid)} for GID {gid.hex()}")
                elif abs(stamp - now) > HOUR_NS:
                    self.fail(f"source timestamp {stamp} ns is {(stamp - now) / 1e9:.1f} s from this clock")
                else:
                    print(f"  attachment: 33 bytes = z_serialize((Int64({seq}), Int64({stamp}), "
                          f"GID {gid.hex()})) ok; checked {(now - stamp) / 1e6:.1f} ms after its source timestamp")
                self.last_seq[gid] = seq
                self.gids.add(gid)
        if len(self.mismatches) == before:
            self.passed += 1

    def check_graph(self, session, domain, topic):
        """The publishers' liveliness tokens, and the GIDs derived from them."""
        mangled = topic.replace("/", "%")
        tokens = []
        for reply in session.liveliness().get(f"@ros2_lv/{domain}/**", timeout=2.0):
            if reply.ok is None:
                continue
            token = str(reply.ok.key_expr)
            parts = token.split("/")
            if len(parts) >= 13 and parts[5] == "MP" and parts[9] == mangled:
                tokens.append(token)
        if not tokens:
            self.fail(f"no publisher token for {topic} on domain {domain}: ros2 topic list would not see it")
            return
        for token in tokens:
            parts = token.split("/")
            print(f"publisher token: node {parts[8].replace('%', '/')} in namespace "
                  f"{parts[7].replace('%', '/')}, type {parts[10]}, QoS {parts[12]}")
            if parts[10:12] != [self.dds, self.hash]:
                self.fail(f"token {token} names {parts[10:12]}, rosbags says {[self.dds, self.hash]}")
        try:
            import xxhash
        except ImportError:
            print("GID from the token: skipped (pip install xxhash to check it)")
            return
        derived = {xxhash.xxh3_128_intdigest(t.encode()).to_bytes(16, "little") for t in tokens}
        unknown = self.gids - derived
        if unknown:
            self.fail(f"GIDs {[g.hex() for g in unknown]} are not the XXH3-128 of any publisher token")
        else:
            print(f"GID: the XXH3-128 of the publisher's token ok ({len(self.gids)} GIDs)")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("-e", "--connect", action="append", required=True,
                        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    parser.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID [0]")
    parser.add_argument("--topic", default="/joint_states", help="fully-qualified topic [/joint_states]")
    parser.add_argument("--type", default="sensor_msgs/msg/JointState",
                        help="message type [sensor_msgs/msg/JointState]")
    parser.add_argument("--count", type=int, default=3, help="samples to check [3]")
    parser.add_argument("--timeout-s", type=float, default=10.0, help="longest wait for them [10]")
    args = parser.parse_args()
    if not args.topic.startswith("/"):
        parser.error("--topic must be fully qualified (start with '/')")

    typestore = get_typestore(Stores.ROS2_JAZZY)
    if args.type not in typestore.types:
        parser.error(f"--type {args.type}: not in rosbags' ROS 2 Jazzy type store")
    checker = Checker(args.type, typestore)
    key = f"{args.domain}/{args.topic.lstrip('/')}/*/*"
    print(f"checking {args.count} samples on {key} against rosbags' {args.type} "
          f"({checker.hash}), connecting to {', '.join(args.connect)}")

    samples = queue.Queue()
    session = open_session(args.connect)
    try:
        subscriber = session.declare_subscriber(key, samples.put)
        deadline = time.monotonic() + args.timeout_s
        checked = 0
        while checked < args.count:
            left = deadline - time.monotonic()
            if left <= 0:
                break
            try:
                sample = samples.get(timeout=left)
            except queue.Empty:
                break
            checker.check(sample)
            checked += 1
        if checked:
            checker.check_graph(session, args.domain, args.topic)
        subscriber.undeclare()
    finally:
        session.close()

    if checker.mismatches:
        print(f"FAILED: {len(checker.mismatches)} mismatches in {checked} samples")
        return 1
    if checked < args.count:
        print(f"TIMEOUT: {checked} of {args.count} samples within {args.timeout_s} s")
        return 3
    print(f"passed: {checker.passed} samples on {args.topic} match rosbags and rmw_zenoh's layout")
    return 0


if __name__ == "__main__":
    sys.exit(main())
