#!/usr/bin/env python3
"""Write tiny LeRobotDataset v3.0 fixtures with LeRobot's own recording API.

Both datasets have the same content, an SO-101 follower at 30 fps: 6-dim ``observation.state`` and ``action`` with
the SO-101 joint names, two cameras (``front`` 48x64 and ``wrist`` 36x48), three episodes (12, 15 and 10 frames)
and two tasks (episodes 0 and 2 share one). ``image`` stores the cameras as ``image`` features (PNG inside the
parquet files), ``video`` as ``video`` features (AV1 mp4 encoded by LeRobot through PyAV, its default
``libsvtav1``), all episodes in one file per camera; ``video_multifile`` is the video dataset with LeRobot's file
limits set so that every episode gets its own data, episodes-metadata and video files spread over chunk
directories.

The data is deterministic and easy to check by eye: joint ``j`` of frame ``f`` in episode ``e`` is
``10*e + j + 0.5*f`` (state) and the same plus 0.25 (action); camera images are a colour gradient plus a white
square that moves one pixel per frame.

After writing, each dataset is loaded back with ``LeRobotDataset(repo_id, root=DIR)`` and LeRobot's own view of it
(episodes, frames, fps, features with shapes, tasks, per-episode lengths, and a few decoded items with per-channel
image means) is written to ``<DIR>.lerobot.json`` beside the dataset directory, so a reader written in another
language can be compared with LeRobot's counts; the decoded pixels of those items go to
``<DIR>.frames.safetensors`` (``"<index>/<camera key>"`` -> uint8 [3,H,W]).

Usage:

    /work/venv/bin/python tools/interop/make_lerobot_datasets.py --out tests/fixtures/lerobot_datasets
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")  # never reach the Hub: everything here is local

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402
from safetensors.torch import save_file  # noqa: E402

JOINTS = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]
FPS = 30
ROBOT_TYPE = "so101_follower"
CAMERAS = {"front": (48, 64), "wrist": (36, 48)}  # (height, width); even sizes for yuv420p video
# Dataset kinds: directory name -> (camera dtype, one file per episode across several chunk directories).
KINDS = {"image": ("image", False), "video": ("video", False), "video_multifile": ("video", True)}
EPISODES = [
    (12, "bring the spoon to the mouth"),
    (15, "wipe the spill on the table"),
    (10, "bring the spoon to the mouth"),
]


def features(camera_dtype: str) -> dict:
    """LeRobot feature spec: state, action and two cameras stored as `camera_dtype` ("image" or "video")."""
    names = [f"{j}.pos" for j in JOINTS]
    feats = {
        "observation.state": {"dtype": "float32", "shape": (len(JOINTS),), "names": names},
        "action": {"dtype": "float32", "shape": (len(JOINTS),), "names": names},
    }
    for cam, (h, w) in CAMERAS.items():
        feats[f"observation.images.{cam}"] = {
            "dtype": camera_dtype,
            "shape": (h, w, 3),
            "names": ["height", "width", "channels"],
        }
    return feats


def camera_image(cam_index: int, episode: int, frame: int, h: int, w: int) -> np.ndarray:
    """uint8 HWC image: gradient background (differs per camera/episode) and a moving 6x6 white square."""
    ys, xs = np.mgrid[0:h, 0:w]
    img = np.empty((h, w, 3), dtype=np.uint8)
    img[..., 0] = (xs * 255 // max(w - 1, 1)).astype(np.uint8)
    img[..., 1] = (ys * 255 // max(h - 1, 1)).astype(np.uint8)
    img[..., 2] = np.uint8((60 * cam_index + 40 * episode) % 256)
    x0 = (2 + frame) % (w - 6)
    y0 = (4 + 2 * episode) % (h - 6)
    img[y0 : y0 + 6, x0 : x0 + 6] = 255
    return img


def write_dataset(root: Path, repo_id: str, camera_dtype: str, split_files: bool = False) -> None:
    """Record the fixture episodes with LeRobotDataset.create/add_frame/save_episode/finalize.

    With ``split_files`` the file-size limits are set tiny and ``chunks_size`` to 2 (LeRobot's
    ``update_chunk_settings``), so every episode starts a new data/video/episodes file and the files spread over
    several chunk directories, exercising the chunk/file indices a reader must follow.
    """
    if root.exists():
        shutil.rmtree(root)
    ds = LeRobotDataset.create(
        repo_id=repo_id,
        fps=FPS,
        features=features(camera_dtype),
        root=root,
        robot_type=ROBOT_TYPE,
        use_videos=camera_dtype == "video",
    )
    if split_files:
        ds.meta.update_chunk_settings(chunks_size=2, data_files_size_in_mb=1e-6, video_files_size_in_mb=1e-6)
    for ep, (length, task) in enumerate(EPISODES):
        for f in range(length):
            state = np.array([10 * ep + j + 0.5 * f for j in range(len(JOINTS))], dtype=np.float32)
            frame = {"observation.state": state, "action": state + np.float32(0.25), "task": task}
            for ci, (cam, (h, w)) in enumerate(CAMERAS.items()):
                frame[f"observation.images.{cam}"] = camera_image(ci, ep, f, h, w)
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    # LeRobot leaves the (now empty) temporary PNG directories behind; they are not part of the format.
    images = root / "images"
    if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)


def lerobot_view(root: Path, repo_id: str) -> dict:
    """What LeRobot itself reports about a dataset on disk (loaded with LeRobotDataset(repo_id, root=...))."""
    ds = LeRobotDataset(repo_id, root=root)
    tasks = {int(row.task_index): str(task) for task, row in ds.meta.tasks.iterrows()}
    episodes = []
    for i in range(ds.meta.total_episodes):
        ep = ds.meta.episodes[i]
        entry = {
            "episode_index": int(ep["episode_index"]),
            "length": int(ep["length"]),
            "tasks": list(ep["tasks"]),
            "dataset_from_index": int(ep["dataset_from_index"]),
            "dataset_to_index": int(ep["dataset_to_index"]),
            "data/chunk_index": int(ep["data/chunk_index"]),
            "data/file_index": int(ep["data/file_index"]),
        }
        for key in ds.meta.video_keys:
            for col in ("chunk_index", "file_index"):
                entry[f"videos/{key}/{col}"] = int(ep[f"videos/{key}/{col}"])
            for col in ("from_timestamp", "to_timestamp"):
                entry[f"videos/{key}/{col}"] = float(ep[f"videos/{key}/{col}"])
        episodes.append(entry)
    feats = {
        name: {"dtype": spec["dtype"], "shape": list(spec["shape"]), "names": spec.get("names")}
        for name, spec in ds.features.items()
    }
    # A few decoded items: first frame, a middle frame and the last frame of the dataset.
    items = []
    for idx in sorted({0, ds.num_frames // 2, ds.num_frames - 1}):
        item = ds[idx]
        entry = {
            "index": int(item["index"]),
            "episode_index": int(item["episode_index"]),
            "frame_index": int(item["frame_index"]),
            "timestamp": float(item["timestamp"]),
            "task_index": int(item["task_index"]),
            "task": item["task"],
            "observation.state": [float(v) for v in item["observation.state"]],
            "action": [float(v) for v in item["action"]],
        }
        for key in ds.meta.camera_keys:
            img: torch.Tensor = item[key]  # float32 CHW in [0,1]
            entry[key] = {
                "shape_chw": list(img.shape),
                "channel_mean": [float(c) for c in img.mean(dim=(1, 2))],
            }
        items.append(entry)
    return {
        "lerobot": __import__("lerobot").__version__,
        "codebase_version": ds.meta.info["codebase_version"],
        "repo_id": repo_id,
        "robot_type": ds.meta.robot_type,
        "fps": ds.fps,
        "num_episodes": ds.num_episodes,
        "num_frames": ds.num_frames,
        "camera_keys": list(ds.meta.camera_keys),
        "video_keys": list(ds.meta.video_keys),
        "tasks": tasks,
        "episodes": episodes,
        "features": feats,
        "items": items,
    }


def decoded_frames(root: Path, repo_id: str, view: dict) -> dict[str, torch.Tensor]:
    """LeRobot's decoded camera frames for the items of ``view``: ``"<index>/<camera key>"`` -> uint8 [3,H,W].

    LeRobot returns float32 in [0,1] made from 8-bit pixels (PNG decode, or torchcodec's RGB24 for video), so
    ``round(x * 255)`` recovers the exact bytes; a reader can compare its own decode with these pixel by pixel.
    """
    ds = LeRobotDataset(repo_id, root=root)
    frames = {}
    for entry in view["items"]:
        item = ds[entry["index"]]
        for key in view["camera_keys"]:
            frames[f"{entry['index']}/{key}"] = (item[key] * 255.0).round().to(torch.uint8).contiguous()
    return frames


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out", type=Path, default=Path("tests/fixtures/lerobot_datasets"), help="directory for image/ and video/"
    )
    parser.add_argument(
        "--kinds",
        nargs="+",
        choices=list(KINDS),
        default=list(KINDS),
        help="which datasets to write",
    )
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for kind in args.kinds:
        root = args.out / kind
        repo_id = f"pact/fixture_{kind}"
        camera_dtype, split_files = KINDS[kind]
        write_dataset(root, repo_id, camera_dtype, split_files)
        view = lerobot_view(root, repo_id)
        (args.out / f"{kind}.lerobot.json").write_text(json.dumps(view, indent=2) + "\n")
        save_file(decoded_frames(root, repo_id, view), str(args.out / f"{kind}.frames.safetensors"))
        print(f"{kind}: {view['num_episodes']} episodes, {view['num_frames']} frames -> {root}")


if __name__ == "__main__":
    main()
