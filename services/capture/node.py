"""``rgs run capture``: the capture node (camera + microphone, a recording, or a scenario)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from services.capture.sources import AUDIO_SOURCES, SOURCES

    g = parser.add_argument_group("capture")
    g.add_argument("--source", choices=sorted(SOURCES), help="frame source (default scenario: the bundled demo scene)")
    g.add_argument("--scenario", metavar="FILE", help="scenario YAML for --source scenario")
    g.add_argument("--recording", metavar="DIR", help="recording folder for --source replay")
    g.add_argument("--bag", metavar="FILE", help="RealSense .bag file to play instead of a device")
    g.add_argument("--device", help="OpenCV camera index / video file / URL, or RealSense serial")
    g.add_argument("--width", type=int)
    g.add_argument("--height", type=int)
    g.add_argument("--fps", type=float)
    g.add_argument("--audio", choices=sorted(AUDIO_SOURCES), help="audio source (default auto)")
    g.add_argument("--wav", metavar="FILE", help="WAV file for --audio wav")
    g.add_argument("--audio-device", dest="audio_device", help="sounddevice input device")
    g.add_argument("--chunk-ms", dest="chunk_ms", type=int, help="audio chunk length, 20-100 ms (default 40)")
    g.add_argument("--color-encoding", dest="color_encoding", choices=["jpeg", "png", "rgb8"])
    g.add_argument("--jpeg-quality", dest="jpeg_quality", type=int)
    g.add_argument(
        "--realtime",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="pace offline sources in real time (--no-realtime: as fast as possible)",
    )
    g.add_argument("--loop", action=argparse.BooleanOptionalAction, default=None, help="loop offline sources")
    g.add_argument("--seed", type=int, help="scenario renderer seed")
    g.add_argument("--robot-model", dest="robot_model", help="robot model for the camera extrinsics (default head)")
    g.add_argument("--max-frames", dest="max_frames", type=int, help="stop after N frames")
    g.add_argument(
        "--wait-subscribers",
        dest="wait_subscribers_s",
        type=float,
        metavar="S",
        help="wait up to S seconds for subscribers before the first frame",
    )
    g.add_argument(
        "--shared-memory",
        dest="shared_memory",
        action="store_true",
        default=None,
        help="send frames from Zenoh shared memory (peers on this host)",
    )


def main(args: argparse.Namespace) -> int:
    from common.cli import bus_config, file_config
    from common.config import load_settings
    from services.capture.core import CaptureSettings, run_capture

    overrides = {"shared_memory": True} if getattr(args, "shared_memory", None) else {}
    bus = bus_config(args, **overrides)
    settings = load_settings(CaptureSettings, "capture", file_config(args), vars(args))
    run_capture(bus, settings)
    return 0
