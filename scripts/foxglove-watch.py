#!/usr/bin/env python3
"""Watch a Foxglove WebSocket server (`sightline view`) as the Foxglove app would: connect,
subscribe to every advertised channel, and count the messages and bytes each sends.

    python3 scripts/foxglove-watch.py ws://127.0.0.1:8765 --seconds 10 [--expect-topic T]

A client that subscribes is what makes the live view build its scene (it builds nothing for
a channel nobody watches), so this is also the load the view's cost is measured under
(docs/PERFORMANCE.md). Needs the `websockets` package (pip install websockets). Exit 1 when
nothing arrives on an expected topic or the server cannot be reached.
"""

import argparse
import asyncio
import json
import struct
import sys
import time

try:
    import websockets
except ImportError:
    print("foxglove-watch: needs the websockets package (pip install websockets)", file=sys.stderr)
    sys.exit(2)

# foxglove 0.30's server speaks these subprotocols (the SDK's names for ws-protocol v1).
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


async def watch(url, seconds, connect_timeout):
    counts, sizes, channels, subscribed = {}, {}, {}, {}
    deadline_connect = time.monotonic() + connect_timeout
    while True:
        try:
            ws = await websockets.connect(url, subprotocols=SUBPROTOCOLS, max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline_connect:
                raise
            await asyncio.sleep(0.5)
    async with ws:
        next_id = 1
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
            except asyncio.TimeoutError:
                break
            except websockets.exceptions.ConnectionClosed:
                # The server stopped (the demo ended): what arrived until then counts.
                break
            if isinstance(msg, str):
                op = json.loads(msg)
                if op.get("op") == "advertise":
                    subs = []
                    for ch in op.get("channels", []):
                        channels[ch["id"]] = ch["topic"]
                        subscribed[next_id] = ch["topic"]
                        subs.append({"id": next_id, "channelId": ch["id"]})
                        next_id += 1
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if len(msg) >= 13 and msg[0] == MESSAGE_DATA:
                (sub_id,) = struct.unpack_from("<I", msg, 1)
                topic = subscribed.get(sub_id, f"?{sub_id}")
                counts[topic] = counts.get(topic, 0) + 1
                sizes[topic] = sizes.get(topic, 0) + len(msg) - 13
    return channels, counts, sizes


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("url")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--connect-timeout", type=float, default=30.0)
    ap.add_argument("--expect-topic", action="append", default=[])
    args = ap.parse_args()
    try:
        channels, counts, sizes = asyncio.run(watch(args.url, args.seconds, args.connect_timeout))
    except OSError as e:
        print(f"foxglove-watch: {args.url}: {e}", file=sys.stderr)
        return 1
    print(f"{len(channels)} channels advertised")
    for topic in sorted(set(channels.values())):
        n = counts.get(topic, 0)
        print(f"  {topic:<48} {n:>6} messages  {sizes.get(topic, 0) / 1e6:>8.2} MB  {n / args.seconds:>6.1f} /s")
    missing = [t for t in args.expect_topic if counts.get(t, 0) == 0]
    if missing:
        print(f"foxglove-watch: nothing arrived on {', '.join(missing)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
