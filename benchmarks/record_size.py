"""The size of a recorded session (`labelbot demo --record`): depth as ROS's compressedDepth (lossless PNG, the
default) against the format before it (sensor_msgs/Image 16UC1, left to MCAP's zstd chunks), in the same run.

Run: python benchmarks/record_size.py [--scene tiny] [--seed 0] [--bag DIR] [--out DIR]
     .venv-kinect/bin/python benchmarks/record_size.py --kinect      (the shared Kinect recording's frame)
Records one demo session (or takes ``--bag``, a labelbot recording), then writes its messages again into two
bags with the same chunk compression (zstd), one per depth format, and prints their bytes per simulated minute,
the split by topic, their ratio and what the PNG costs per frame (CPU). A Kinect recording's frames compress
differently (registered depth repeats pixels; see docs/record.md).
"""
from __future__ import annotations

import argparse
import collections
import pathlib
import statistics
import tempfile
import time

from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

from labelbot.service.adapters.recorder import topic_of
from labelbot.wire import messages as msg

DEPTH_TOPICS = {topic_of("camera_depth", "raw"), topic_of("camera_depth", "png")}


def record_demo(scene: str, seed: int, out: pathlib.Path) -> pathlib.Path:
    from labelbot.service.demo.run import run_demo
    bag = out / "demo" / "recording"
    run_demo(scene, seed=seed, out_dir=out / "demo", progress=None, config={"record": {"enabled": True, "path": str(bag)}})
    return bag


def rewrite(src: pathlib.Path, dst: pathlib.Path, depth_format: str) -> tuple[dict[str, int], list[float]]:
    """The bag ``src`` written again as ``dst`` with depth in ``depth_format``: bytes per topic (message data),
    and the CPU seconds of each depth conversion."""
    store = msg.typestore()
    sizes: dict[str, int] = collections.Counter()
    cpu: list[float] = []
    writer = Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    writer.open()
    conns: dict[str, object] = {}
    with Reader(src) as reader:
        for conn, t, data in reader.messages():
            topic, msgtype = conn.topic, conn.msgtype
            if topic in DEPTH_TOPICS:
                c0 = time.process_time()
                if topic == topic_of("camera_depth", "png"):
                    stamp, frame_id, depth = msg.compressed_depth_from_cdr(data)
                else:
                    stamp, frame_id, depth = msg.depth_from_cdr(data)
                if depth_format == "png":
                    data = msg.compressed_depth_to_cdr(stamp, depth, frame_id)
                    topic, msgtype = topic_of("camera_depth", "png"), msg.COMPRESSED_IMAGE
                else:
                    data = msg.depth_to_cdr(stamp, depth, frame_id)
                    topic, msgtype = topic_of("camera_depth", "raw"), msg.IMAGE
                cpu.append(time.process_time() - c0)
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], t, data)
            sizes[topic] += len(data)
    writer.close()
    return sizes, cpu


def kinect_frame() -> None:
    """The shared Kinect recording's frame (the Kinect's environment): its colour JPEG as it came, and its depth
    registered to colour (CPU) in each format, zstd level 3 as MCAP's chunks apply it (one frame on its own)."""
    import threading

    import zstandard

    from labelbot.drivers.camera_k4a_playback import KinectPlaybackCamera
    path = pathlib.Path(__file__).resolve().parents[1] / "tests" / "data" / "azure_kinect_recording" / "recording.mkv"
    got, done = [], threading.Event()
    camera = KinectPlaybackCamera(str(path), rate="fast", progress=False)
    camera.start(lambda f: (got.append(f), done.set()))
    done.wait(60)
    camera.stop()
    frame = got[0]
    z = zstandard.ZstdCompressor(level=3)
    raw = len(z.compress(msg.depth_to_cdr(frame.stamp_ns, frame.depth_mm)))
    png = len(z.compress(msg.compressed_depth_to_cdr(frame.stamp_ns, frame.depth_mm)))
    colour = len(msg.jpeg_bytes_to_cdr(frame.stamp_ns, frame.encoded))
    print(f"Kinect frame ({path.name}, depth registered on the CPU): colour {colour / 1e3:.0f} kB as it came; depth raw "
          f"{raw / 1e3:.0f} kB, png {png / 1e3:.0f} kB; a frame {(colour + raw) / 1e3:.0f} -> {(colour + png) / 1e3:.0f} kB "
          f"({(colour + png) / (colour + raw):.3f})")


def bag_bytes(bag: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in bag.glob("*.mcap"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="tiny")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bag", help="a labelbot recording to measure instead of recording a demo")
    ap.add_argument("--out", help="where to write (default: a temporary folder)")
    ap.add_argument("--kinect", action="store_true", help="only the shared Kinect recording's frame (needs pyk4a)")
    args = ap.parse_args()
    if args.kinect:
        kinect_frame()
        return
    out = pathlib.Path(args.out or tempfile.mkdtemp(prefix="record-size-"))
    bag = pathlib.Path(args.bag) if args.bag else record_demo(args.scene, args.seed, out)
    with Reader(bag) as reader:
        minutes = (reader.end_time - reader.start_time) / 60e9
    rows = {}
    for fmt in ("raw", "png"):
        sizes, cpu = rewrite(bag, out / f"as-{fmt}", fmt)
        rows[fmt] = (bag_bytes(out / f"as-{fmt}"), sizes, cpu)
    print(f"bag: {bag} ({minutes * 60:.1f} s of bag time); the recorder's own file {bag_bytes(bag) / 1e6:.1f} MB")
    for fmt, (total, sizes, cpu) in rows.items():
        depth = sum(v for k, v in sizes.items() if k in DEPTH_TOPICS)
        colour = sizes.get(topic_of("camera_color"), 0)
        other = sum(sizes.values()) - depth - colour
        print(f"depth {fmt:>3}: {total / 1e6:7.1f} MB on disk, {total / 1e6 / minutes:6.1f} MB per minute; message data "
              f"depth {depth / 1e6:.1f} MB, colour {colour / 1e6:.1f} MB, the rest {other / 1e6:.1f} MB; "
              f"{len(cpu)} depth frames, {statistics.median(cpu) * 1000:.1f} ms CPU each (median)")
    print(f"ratio png / raw (same messages, same zstd chunks): {rows['png'][0] / rows['raw'][0]:.3f}")


if __name__ == "__main__":
    main()
