"""Writing episodes into one MCAP file (`LogWriter`), atomically.

The file is written to a temporary beside it (`crs_mujoco.files.make_temporary`, which
also removes the temporaries killed writers left in that folder) and renamed into place
on `close()`; a write that fails (a full disk, `File too large`) is an OSError naming the
log file, and leaves no temporary.
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_protobuf.schema import register_schema

from crs_mujoco.files import make_temporary, move_into_place, named
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.record.mcap import layout
from crs_mujoco.record.mcap.scene import scene_update, stamp, trail_points, transforms
from crs_mujoco.record.mcap.schema import (
    EPISODE_META,
    LOG_META,
    METRICS_SCHEMA,
    events,
    metrics,
    metrics_schema,
)
from crs_mujoco.record.trace import EpisodeTrace

CHUNK_BYTES = 1 << 20


PHASE_SEPARATION_PERIODS = 1
"""Control periods between the last frame of an episode and the next one's start."""


@functools.lru_cache(maxsize=32)
def control_period_s(config: EnvConfig) -> float:
    """Seconds of one control step: the MJCF's `option/timestep`."""
    from crs_mujoco.sim.mjcf import env_spec

    return float(env_spec(config).option.timestep)


@functools.lru_cache(maxsize=32)
def _compiled_xml(config: EnvConfig) -> str:
    from crs_mujoco.sim.mjcf import env_xml

    return env_xml(config)


def _json_meta(values: dict[str, Any]) -> dict[str, str]:
    """MCAP metadata values are strings: scalars as text, the rest as JSON."""
    return {
        k: v if isinstance(v, str) else json.dumps(v, sort_keys=True) for k, v in values.items()
    }


class LogWriter:
    """Writes episodes into one MCAP file; the file appears (atomically) on `close()`.

    `labels` describe the whole file (run folder, phase, policies); `provenance` is
    `crs_mujoco.files.provenance()`; `trail` is the number of past positions drawn per
    agent. A failed write raises an OSError naming `path`; the caller then `abort()`s
    (the context manager does).
    """

    def __init__(
        self,
        path: Path,
        labels: dict[str, Any] | None = None,
        provenance: dict[str, Any] | None = None,
        trail: int = 20,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.labels = dict(labels or {})
        self.provenance = dict(provenance or {})
        self.trail = trail
        fd, self._tmp = make_temporary(self.path)
        self._file = os.fdopen(fd, "wb")
        try:
            self._writer = McapWriter(
                self._file, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD
            )
            self._writer.start(profile="", library="crs_mujoco")
        except OSError as err:
            self.abort()
            raise named(err, self.path) from None
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._shape: tuple[int, int] | None = None
        self._configs: list[EnvConfig] = []
        self.episodes: list[dict[str, Any]] = []
        self.next_time_ns = 0
        self.messages = 0

    def _register(self, config: EnvConfig) -> None:
        shape = (config.n_pursuers, config.n_evaders)
        if self._shape is None:
            self._shape = shape
            w = self._writer
            for topic, cls in (("/scene", SceneUpdate), ("/tf", FrameTransforms), ("/events", Log)):
                self._channels[topic] = w.register_channel(
                    topic=topic, message_encoding="protobuf", schema_id=register_schema(w, cls)
                )
            schema = w.register_schema(
                name=METRICS_SCHEMA,
                encoding="jsonschema",
                data=json.dumps(metrics_schema(config)).encode(),
            )
            self._channels["/metrics"] = w.register_channel(
                topic="/metrics", message_encoding="json", schema_id=schema
            )
            self._sequence = dict.fromkeys(self._channels, 0)
        elif shape != self._shape:
            raise ValueError(
                f"{self.path}: an episode with {shape[0]} pursuers / {shape[1]} evaders cannot "
                f"join a log of {self._shape[0]} / {self._shape[1]}: one team size per file"
            )
        if config not in self._configs:
            self._configs.append(config)

    def _put(self, topic: str, data: bytes, time_ns: int) -> None:
        self._writer.add_message(
            channel_id=self._channels[topic],
            log_time=time_ns,
            publish_time=time_ns,
            data=data,
            sequence=self._sequence[topic],
        )
        self._sequence[topic] += 1
        self.messages += 1

    def add(self, trace: EpisodeTrace) -> None:
        """Append one recorded episode (finished, or cut short: it is logged as it is)."""
        try:
            self._add(trace)
        except OSError as err:
            raise named(err, self.path) from None

    def _add(self, trace: EpisodeTrace) -> None:
        if not trace.frames:
            raise ValueError("an episode trace without frames cannot be logged")
        self._register(trace.config)
        index = len(self.episodes)
        period_ns = round(control_period_s(trace.config) * 1e9)
        start = self.next_time_ns
        trails = trail_points(trace)
        for t in range(len(trace.frames)):
            now = start + t * period_ns
            scene = scene_update(trace, t, now, self.trail, trails)
            self._put("/tf", transforms(trace, t, now).SerializeToString(), now)
            self._put("/scene", scene.SerializeToString(), now)
            self._put("/metrics", json.dumps(metrics(trace, t, index)).encode(), now)
            for level, text in events(trace, t, index):
                log = Log(timestamp=stamp(now), level=level, message=text, name="crs_mujoco")
                self._put("/events", log.SerializeToString(), now)
        end = start + (len(trace.frames) - 1) * period_ns
        self.next_time_ns = end + (1 + PHASE_SEPARATION_PERIODS) * period_ns
        entry = {
            "index": index,
            "labels": trace.labels,
            "seed_entropy": trace.seed_entropy,
            "seed_key": trace.seed_key,
            "episode": trace.episode,
            "steps": trace.length,
            "outcome": trace.outcome,
            "start_time_ns": start,
            "end_time_ns": end,
            "period_ns": period_ns,
            "config": trace.config.to_dict(),
            "obstacles": trace.obstacles,
        }
        self.episodes.append(entry)
        self._writer.add_metadata(EPISODE_META, _json_meta(entry))

    def close(self) -> Path:
        """Finish the file (metadata, attachments, the Foxglove layout of its first
        config's arena and teams, summary) and move it into place."""
        try:
            return self._close()
        except OSError as err:
            self.abort()
            raise named(err, self.path) from None
        except BaseException:
            self.abort()
            raise

    def _close(self) -> Path:
        w = self._writer
        w.add_metadata(
            LOG_META,
            _json_meta(
                {
                    "labels": self.labels,
                    "episodes": len(self.episodes),
                    "time_epoch": "t = 0 of the first episode; log_time = publish_time = "
                    "simulation time in ns",
                    "units": "grid cells as metres in frame 'world'",
                    **self.provenance,
                }
            ),
        )
        if self._configs:
            layout.embed(w, self._configs[0])
        for n, config in enumerate(self._configs):
            name = "model.xml" if len(self._configs) == 1 else f"model-{n}.xml"
            w.add_attachment(0, 0, name, "application/xml", _compiled_xml(config).encode())
        configs = [c.to_dict() for c in self._configs]
        w.add_attachment(
            0,
            0,
            "config.json",
            "application/json",
            json.dumps(
                {"labels": self.labels, "configs": configs, **self.provenance}, indent=2
            ).encode(),
        )
        w.finish()
        self._file.close()
        move_into_place(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file (a failure to flush it, as the one that stopped it,
        is of no matter now)."""
        try:
            self._file.close()
        except OSError:
            pass
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(self, kind, value, tb) -> None:
        if kind is None:
            self.close()
        else:
            self.abort()


def write_log(
    path: Path,
    traces: Iterable[EpisodeTrace],
    labels: dict[str, Any] | None = None,
    provenance: dict[str, Any] | None = None,
    trail: int = 20,
) -> Path:
    """Write the traces into one MCAP file at `path` (atomically)."""
    with LogWriter(path, labels, provenance, trail) as writer:
        for trace in traces:
            writer.add(trace)
    return Path(path)


_WRITERS: dict[str, LogWriter] = {}
"""Open log files of the process that writes them (the background writer, or this one)."""


def write_task(
    path: str,
    name: str,
    labels: dict,
    provenance: dict,
    trail: int,
    trace: EpisodeTrace | None,
    close: bool,
) -> dict | None:
    """Add `trace` to the log file `name` (opened on first use); close it when asked.

    Returns the closed file's index entry, or None while it stays open.
    """
    writer = _WRITERS.get(name)
    if writer is None:
        writer = _WRITERS[name] = LogWriter(Path(path), labels, provenance, trail)
    try:
        if trace is not None:
            writer.add(trace)
        if not close:
            return None
        _WRITERS.pop(name)
        closed = writer.close()
    except BaseException:
        _WRITERS.pop(name, None)
        writer.abort()
        raise
    return {**index_entry(name, labels.get("phase"), writer.episodes), "path": str(closed)}


def abort_open() -> None:
    """Drop every log file this process still has open (a writer process ending)."""
    for name in list(_WRITERS):
        _WRITERS.pop(name).abort()


def index_entry(name: str, phase: str | None, episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """A file's entry of `index.json` from its `crs_mujoco.episode` records (what
    `write_task` returns for a file it closes, less its path)."""
    return {
        "file": name,
        "phase": phase,
        "episodes": [
            {
                **{k: (e.get("labels") or {}).get(k) for k in ("run", "cell", "seed")},
                "episode": e["episode"],
                "steps": e["steps"],
                "outcome": e["outcome"],
                "start_time_ns": e["start_time_ns"],
                "end_time_ns": e["end_time_ns"],
            }
            for e in episodes
        ],
    }
