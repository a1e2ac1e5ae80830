"""Writing LeRobotDataset v3.0, the layout LeRobot's policies and the Hugging Face Hub read.

A dataset is a folder:

    meta/info.json                           features, fps, paths, totals ("codebase_version": "v3.0")
    meta/stats.json                          min, max, mean, std, count, q01..q99 per feature
    meta/tasks.parquet                       task (the language instruction) -> task_index
    meta/episodes/chunk-000/file-000.parquet one row per episode: its task, length, rows and video span
    data/chunk-CCC/file-FFF.parquet          one row per frame: the numeric features, timestamp,
                                             frame_index, episode_index, index, task_index
    videos/<camera>/chunk-CCC/file-FFF.mp4   the camera's frames, episodes one after another

Episodes go to file ``episode_index // episodes_per_file`` (chunk ``file // chunks_size``), data and
video alike. Frames are stamped ``frame_index / fps`` (what LeRobot's video lookup expects) and
encoded as LeRobot encodes them (AV1 through PyAV's libsvtav1, yuv420p, a key frame every 2 frames,
crf 30). With ``video=False`` each camera is an ``image`` feature instead: PNG bytes in the data
parquet, decoded by PIL, lossless.

``LeRobotWriter`` is format only: what the frames are and where they come from is its caller's
(``ela export lerobot``, orchestration/commands/export.py).
"""

from __future__ import annotations

import io
import json
import os
import shutil
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

CODEBASE_VERSION = "v3.0"
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = "data/" + CHUNK_FILE + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE.format(chunk_index=0, file_index=0) + ".parquet"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
INDEX_FEATURES = ("timestamp", "frame_index", "episode_index", "index", "task_index")


@dataclass(frozen=True)
class Feature:
    """A per-frame numeric feature: its dtype, shape and the names of its elements."""

    dtype: str  # "float32", "float64", "int64", "bool" or "string"
    shape: tuple[int, ...]
    names: list[str] | None = None


@dataclass
class _File:
    """The data file and the video files being written: file index and what goes in them."""

    index: int
    rows: list[dict] = field(default_factory=list)
    videos: dict = field(default_factory=dict)  # camera -> (container, stream, frames so far)


class LeRobotWriter:
    """Writes episodes into a new LeRobotDataset v3.0 folder; ``finalize()`` writes the metadata.

    features: the numeric per-frame features (``"observation.state"``, ``"action"``, ...); cameras:
    camera key (``"observation.images.front"``) -> (height, width). ``out`` must not exist or be empty.
    """

    def __init__(
        self,
        out: str | os.PathLike,
        fps: int,
        features: dict[str, Feature],
        cameras: dict[str, tuple[int, int]],
        robot_type: str | None = None,
        video: bool = True,
        codec: str = "libsvtav1",
        episodes_per_file: int = 1000,
        chunks_size: int = 1000,
    ):
        self.root = Path(out)
        if self.root.exists() and any(self.root.iterdir()):
            raise FileExistsError(f"{self.root}: not empty; a LeRobot export writes a new folder")
        if fps < 1:
            raise ValueError(f"fps={fps}: expected a positive integer")
        clash = set(features) & (set(cameras) | set(INDEX_FEATURES))
        if clash:
            raise ValueError(f"features {sorted(clash)}: names a camera or an index column")
        self.fps, self.features, self.cameras = int(fps), dict(features), dict(cameras)
        self.robot_type, self.video, self.codec = robot_type, video, codec
        self.episodes_per_file, self.chunks_size = episodes_per_file, chunks_size
        if video:
            import av

            if codec not in av.codecs_available:
                raise ValueError(f"codec {codec!r}: this PyAV build has no such encoder")
        self.root.mkdir(parents=True, exist_ok=True)
        self.tasks: dict[str, int] = {}
        self.episodes: list[dict] = []
        self.frames = 0
        self._file: _File | None = None
        self._values: dict[str, list[np.ndarray]] = {k: [] for k in [*features, *cameras, "timestamp"]}

    # ---- episodes -------------------------------------------------------------------------------
    def add_episode(
        self,
        task: str,
        frames: dict[str, np.ndarray],
        images: dict[str, np.ndarray],
        meta: dict | None = None,
    ) -> int:
        """Append one episode: ``frames`` feature -> [T, *shape] values, ``images`` camera -> [T, H, W, 3]
        uint8; ``meta``: extra columns of its row in meta/episodes. Returns its episode index."""
        length = self._check(frames, images)
        index = len(self.episodes)
        task_index = self.tasks.setdefault(task, len(self.tasks))
        file = self._file_for(index)
        chunk, file_index = divmod(file.index, self.chunks_size)
        row = {
            "episode_index": index,
            "tasks": [task],
            "length": length,
            "data/chunk_index": chunk,
            "data/file_index": file_index,
            "dataset_from_index": self.frames,
            "dataset_to_index": self.frames + length,
        }
        timestamps = np.arange(length, dtype=np.float32) / self.fps
        for camera, pixels in images.items():
            row.update(self._add_video(file, camera, pixels) if self.video else {})
            self._values[camera].append(_image_stats_input(pixels))
        for t in range(length):
            frame = {key: _cell(frames[key][t], spec) for key, spec in self.features.items()}
            if not self.video:
                frame.update({camera: {"bytes": _png(images[camera][t]), "path": None} for camera in images})
            frame.update(
                timestamp=float(timestamps[t]),
                frame_index=t,
                episode_index=index,
                index=self.frames + t,
                task_index=task_index,
            )
            file.rows.append(frame)
        for key in self.features:
            self._values[key].append(np.asarray(frames[key]).reshape(length, -1))
        self._values["timestamp"].append(timestamps.reshape(-1, 1))
        row.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        row.update(meta or {})
        self.episodes.append(row)
        self.frames += length
        return index

    def _check(self, frames: dict[str, np.ndarray], images: dict[str, np.ndarray]) -> int:
        if set(frames) != set(self.features) or set(images) != set(self.cameras):
            raise ValueError(
                f"episode has features {sorted(frames)} and cameras {sorted(images)}; "
                f"the dataset's are {sorted(self.features)} and {sorted(self.cameras)}"
            )
        lengths = {len(v) for v in [*frames.values(), *images.values()]}
        if len(lengths) != 1 or 0 in lengths:
            raise ValueError(
                f"episode's features and cameras differ in length or are empty: {sorted(lengths)}"
            )
        for camera, pixels in images.items():
            h, w = self.cameras[camera]
            if pixels.dtype != np.uint8 or pixels.shape[1:] != (h, w, 3):
                raise ValueError(
                    f"{camera}: images {pixels.dtype} {pixels.shape[1:]}, expected uint8 ({h}, {w}, 3)"
                )
        return lengths.pop()

    # ---- files ----------------------------------------------------------------------------------
    def _file_for(self, episode_index: int) -> _File:
        index = episode_index // self.episodes_per_file
        if self._file is None or self._file.index != index:
            self._close_file()
            self._file = _File(index)
        return self._file

    def _path(self, template: str, file_index: int, **keys) -> Path:
        chunk, file = divmod(file_index, self.chunks_size)
        path = self.root / template.format(chunk_index=chunk, file_index=file, **keys)
        path.parent.mkdir(parents=True, exist_ok=True)
        return path

    def _add_video(self, file: _File, camera: str, pixels: np.ndarray) -> dict:
        import av

        if camera not in file.videos:
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1's banner and per-file info lines: errors only
            container = av.open(str(self._path(VIDEO_PATH, file.index, video_key=camera)), "w")
            options = {"g": "2", "crf": "30"} if self.codec == "libsvtav1" else {"g": "2"}
            stream = container.add_stream(self.codec, rate=self.fps, options=options)
            stream.height, stream.width = self.cameras[camera]
            stream.pix_fmt = "yuv420p"
            stream.time_base = Fraction(1, self.fps)
            file.videos[camera] = [container, stream, 0]
        container, stream, start = file.videos[camera]
        for t, image in enumerate(pixels):
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            frame.pts, frame.time_base = start + t, Fraction(1, self.fps)
            container.mux(stream.encode(frame))
        file.videos[camera][2] = start + len(pixels)
        chunk, file_index = divmod(file.index, self.chunks_size)
        return {
            f"videos/{camera}/chunk_index": chunk,
            f"videos/{camera}/file_index": file_index,
            f"videos/{camera}/from_timestamp": start / self.fps,
            f"videos/{camera}/to_timestamp": (start + len(pixels)) / self.fps,
        }

    def _close_file(self) -> None:
        if self._file is None:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        for container, stream, _ in self._file.videos.values():
            container.mux(stream.encode(None))  # flush the encoder
            container.close()
        types = {key: _arrow_type(spec) for key, spec in self.features.items()}
        if not self.video:
            types.update(
                {c: pa.struct([("bytes", pa.binary()), ("path", pa.string())]) for c in self.cameras}
            )
        types.update(timestamp=pa.float32(), frame_index=pa.int64(), episode_index=pa.int64())
        types.update(index=pa.int64(), task_index=pa.int64())
        schema = pa.schema([(k, t) for k, t in types.items()])
        table = pa.Table.from_pylist(self._file.rows, schema=schema)
        pq.write_table(table, self._path(DATA_PATH, self._file.index))
        self._file = None

    # ---- metadata -------------------------------------------------------------------------------
    def finalize(self) -> dict:
        """Close the open files and write meta/; returns info.json's content."""
        import pandas as pd

        if not self.episodes:
            shutil.rmtree(self.root)
            raise ValueError("no episodes to write: the export would be an empty dataset")
        self._close_file()
        tasks = pd.DataFrame({"task_index": list(self.tasks.values())}, index=list(self.tasks))
        (self.root / "meta").mkdir(exist_ok=True)
        tasks.to_parquet(self.root / "meta" / "tasks.parquet")
        episodes = pd.DataFrame(self.episodes)
        path = self.root / EPISODES_PATH
        path.parent.mkdir(parents=True, exist_ok=True)
        episodes.to_parquet(path, index=False)
        info = self._info()
        (self.root / "meta" / "info.json").write_text(json.dumps(info, indent=4))
        stats = {key: _stats(np.concatenate(v)) for key, v in self._values.items()}
        stats = {key: s for key, s in stats.items() if s}  # strings have none
        for camera in self.cameras:  # LeRobot keeps image stats per channel, shape [3, 1, 1], in [0, 1]
            stats[camera] = {
                k: np.asarray(v).reshape(3, 1, 1).tolist() if k != "count" else v
                for k, v in stats[camera].items()
            }
        (self.root / "meta" / "stats.json").write_text(json.dumps(stats, indent=4))
        return info

    def _info(self) -> dict:
        features = {}
        for camera, (h, w) in self.cameras.items():
            features[camera] = {
                "dtype": "video" if self.video else "image",
                "shape": [h, w, 3],
                "names": ["height", "width", "channels"],
            }
            if self.video:
                features[camera]["info"] = {
                    "video.height": h,
                    "video.width": w,
                    "video.codec": {"libsvtav1": "av1", "libx264": "h264"}.get(self.codec, self.codec),
                    "video.pix_fmt": "yuv420p",
                    "video.is_depth_map": False,
                    "video.fps": self.fps,
                    "video.channels": 3,
                    "has_audio": False,
                }
        for key, spec in self.features.items():
            features[key] = {"dtype": spec.dtype, "shape": list(spec.shape), "names": spec.names}
        features["timestamp"] = {"dtype": "float32", "shape": [1], "names": None}
        for key in INDEX_FEATURES[1:]:
            features[key] = {"dtype": "int64", "shape": [1], "names": None}
        return {
            "codebase_version": CODEBASE_VERSION,
            "robot_type": self.robot_type,
            "total_episodes": len(self.episodes),
            "total_frames": self.frames,
            "total_tasks": len(self.tasks),
            "chunks_size": self.chunks_size,
            "data_files_size_in_mb": 100,
            "video_files_size_in_mb": 200,
            "fps": self.fps,
            "splits": {"train": f"0:{len(self.episodes)}"},
            "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if self.video else None,
            "features": features,
        }


def _arrow_type(spec: Feature):
    import pyarrow as pa

    scalar = pa.string() if spec.dtype == "string" else pa.from_numpy_dtype(np.dtype(spec.dtype))
    if tuple(spec.shape) == (1,):
        return scalar
    if len(spec.shape) != 1:
        raise ValueError(f"feature shape {spec.shape}: this writer handles scalars and vectors")
    return pa.list_(scalar, spec.shape[0])


def _cell(value, spec: Feature):
    if spec.dtype == "string":
        return str(value)
    array = np.asarray(value, dtype=spec.dtype).reshape(-1)
    return array.item() if tuple(spec.shape) == (1,) else array.tolist()


def _png(image: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG")
    return buf.getvalue()


def _image_stats_input(pixels: np.ndarray) -> np.ndarray:
    """[T*H*W/step², 3] float in [0, 1]: the pixels every 4th row and column (stats, not training)."""
    return (pixels[:, ::4, ::4].reshape(-1, 3) / 255.0).astype(np.float64)


def _stats(values: np.ndarray) -> dict:
    """LeRobot's per-feature statistics over axis 0 of ``values`` [N, D] (strings have none)."""
    if values.dtype.kind not in "biuf":
        return {}
    x = values.astype(np.float64)
    out = {
        "min": x.min(0).tolist(),
        "max": x.max(0).tolist(),
        "mean": x.mean(0).tolist(),
        "std": x.std(0).tolist(),
        "count": [int(len(x))],
    }
    for q in QUANTILES:
        out[f"q{round(q * 100):02d}"] = np.quantile(x, q, axis=0).tolist()
    return out
