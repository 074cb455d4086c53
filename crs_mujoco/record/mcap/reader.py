"""Reading a crs_mujoco MCAP log back: metadata, episodes, traces, attachments."""

from __future__ import annotations

import bisect
import json
import struct
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log

from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.rewards import TERMS
from crs_mujoco.game.sensor import REGIME_NAMES
from crs_mujoco.game.sides import team_ids
from crs_mujoco.record.mcap import layout
from crs_mujoco.record.mcap.schema import EPISODE_META, LOG_META
from crs_mujoco.record.trace import EpisodeTrace, Frame, Step

STEP_TOPICS = ("/metrics", "/tf", "/scene")
"""The topics with one message per frame (t = 0 .. T) of an episode."""


class LogError(ValueError):
    """A log file that cannot be read, or does not hold what a crs_mujoco log holds."""


@dataclass
class LogContents:
    """What a crs_mujoco log holds, decoded."""

    path: Path
    meta: dict[str, Any]
    episodes: list[dict[str, Any]]
    """The `crs_mujoco.episode` metadata records, in order."""
    traces: list[EpisodeTrace]
    """One per episode, rebuilt from `/metrics`."""
    tf_positions: list[dict[str, np.ndarray]] = field(default_factory=list)
    """Per episode: agent id -> (T + 1, 2) positions from `/tf`."""
    events: list[tuple[int, int, str]] = field(default_factory=list)
    """(time_ns, level, message) of every `/events` message."""
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    """name -> (media type, data)."""
    schemas: dict[str, str] = field(default_factory=dict)
    """topic -> schema name."""
    message_count: int = 0
    layout: dict[str, Any] | None = None
    """The Foxglove layout embedded in the file (`layout.METADATA`), if any."""
    metrics: list[list[bytes]] = field(default_factory=list)
    """Per episode: its `/metrics` messages as written (JSON bytes), in file order."""
    times: list[dict[str, list[int]]] = field(default_factory=list)
    """Per episode: topic (`/metrics`, `/tf`, `/scene`) -> the log times (ns) of its
    messages, in file order."""


def _unreadable(path: Path, err: Exception) -> LogError:
    return LogError(
        f"{path}: not a readable MCAP log ({type(err).__name__}: {err}); "
        "the file may be truncated or corrupt"
    )


def _check_is_ours(path: Path, meta: dict[str, Any]) -> None:
    if not meta:
        raise LogError(f"{path}: an MCAP file, but not a crs_mujoco log (no {LOG_META} metadata)")


def _unjson(values: dict[str, str]) -> dict[str, Any]:
    out = {}
    for k, v in values.items():
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _trace_from_metrics(entry: dict, messages: list[dict]) -> EpisodeTrace:
    config = EnvConfig.from_dict(entry["config"])
    pursuers, evaders = team_ids(config)
    trace = EpisodeTrace(
        config=config,
        seed_entropy=int(entry["seed_entropy"]),
        seed_key=int(entry["seed_key"]),
        episode=int(entry["episode"]),
        labels=entry.get("labels") or {},
        obstacles=entry.get("obstacles") or [],
    )
    regime_code = {name: i for i, name in enumerate(REGIME_NAMES)}
    outcome_code = {name: i for i, name in enumerate(core.OUTCOME_NAMES)}
    position = np.float64 if trace.config.physical else np.int64
    for m in messages:
        p = [m[n] for n in pursuers]
        e = [m[n] for n in evaders]
        frame = Frame(
            t=int(m["t"]),
            pursuer_pos=np.array([[a["x"], a["y"]] for a in p], dtype=position),
            evader_pos=np.array([[a["x"], a["y"]] for a in e], dtype=position),
            pursuer_in_play=np.array([a["in_play"] for a in p], dtype=bool),
            evader_in_play=np.array([a["in_play"] for a in e], dtype=bool),
            regime=np.array(
                [[regime_code[a["evaders"][ev]["regime"]] for ev in evaders] for a in p],
                dtype=np.int8,
            ).reshape(len(p), len(e)),
            perceived_pos=np.array(
                [
                    [
                        [a["evaders"][ev]["perceived_x"], a["evaders"][ev]["perceived_y"]]
                        for ev in evaders
                    ]
                    for a in p
                ],
                dtype=position,
            ).reshape(len(p), len(e), 2),
            evader_captured=np.array([a["captured"] for a in e], dtype=bool),
            age=_ages(p, evaders),
        )
        if frame.t > 0 and trace.frames:  # (a first frame past t = 0: verify says so)
            prev = trace.frames[-1]
            trace.steps.append(
                Step(
                    t=frame.t,
                    pursuer_action=np.array([a["action"] for a in p], dtype=np.int64),
                    evader_action=np.array([a["action"] for a in e], dtype=np.int64),
                    pursuer_mask=np.array([a["mask"] for a in p], dtype=bool),
                    evader_mask=np.array([a["mask"] for a in e], dtype=bool),
                    pursuer_reward=np.array([a["reward"]["total"] for a in p]),
                    evader_reward=np.array([a["reward"]["total"] for a in e]),
                    pursuer_terms={
                        n: np.array([a["reward"][n.split("/")[1]] for a in p]) for n in TERMS
                    },
                    evader_terms={
                        n: np.array([a["reward"][n.split("/")[1]] for a in e]) for n in TERMS
                    },
                    captured=frame.evader_captured & ~prev.evader_captured,
                    pursuer_left=prev.pursuer_in_play & ~frame.pursuer_in_play,
                    evader_left=prev.evader_in_play & ~frame.evader_in_play,
                    pursuer_blocked=np.array([a["blocked"] for a in p], dtype=bool),
                    evader_blocked=np.array([a["blocked"] for a in e], dtype=bool),
                    outcome=outcome_code[m["outcome"]],
                )
            )
        trace.frames.append(frame)
    return trace


_MAGIC = b"\x89MCAP0\r\n"
_ATTACHMENT, _DATA_END, _FOOTER = 0x09, 0x0F, 0x02
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


def check_crcs(path: Path, data: bytes) -> None:
    """Check the CRCs of an MCAP file's bytes that the mcap reader leaves unchecked: each
    attachment's, the data section's (when written: 0 means "not computed") and the
    summary section's (the footer's). A mismatch raises LogError naming the record.
    The chunks' CRCs are checked by the reader (`validate_crcs=True`)."""
    footer = len(data) - len(_MAGIC) - _FOOTER_BYTES
    if footer < len(_MAGIC) or data[footer] != _FOOTER or not data.endswith(_MAGIC):
        return  # not a whole MCAP file: the reader says what is wrong with it
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer + 9)
    at = len(_MAGIC)
    end = summary_start or footer
    while at + 9 <= end:
        opcode, length = data[at], struct.unpack_from("<Q", data, at + 1)[0]
        content = at + 9
        if content + length > end:
            break
        if opcode == _ATTACHMENT and length >= 4:
            stored = struct.unpack_from("<I", data, content + length - 4)[0]
            _compare(
                path, stored, data[content : content + length - 4], _attachment_name(data, content)
            )
        elif opcode == _DATA_END and length >= 4:
            stored = struct.unpack_from("<I", data, content)[0]
            _compare(path, stored, data[:at], "the data section")
            break
        at = content + length
    _compare(
        path,
        summary_crc,
        data[summary_start or footer : len(data) - len(_MAGIC) - 4],
        "the summary section",
    )


def _attachment_name(data: bytes, content: int) -> str:
    (size,) = struct.unpack_from("<I", data, content + 16)  # after log_time, create_time
    name = data[content + 20 : content + 20 + size].decode("utf-8", "replace")
    return f"attachment {name!r}"


def _compare(path: Path, stored: int, covered: bytes, what: str) -> None:
    if stored == 0:  # the writer did not compute it
        return
    computed = zlib.crc32(covered)
    if computed != stored:
        raise LogError(
            f"{path}: {what} CRC mismatch (stored {stored:08x}, computed {computed:08x}): "
            "the file changed after it was written"
        )


def read_metadata(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(the file's `crs_mujoco.log` metadata, the `crs_mujoco.episode` records) of a log,
    without decoding its messages. An unreadable or foreign file raises LogError."""
    from mcap.reader import make_reader

    path = Path(path)
    meta: dict[str, Any] = {}
    episodes: list[dict[str, Any]] = []
    try:
        with path.open("rb") as f:
            for record in make_reader(f).iter_metadata():
                if record.name == LOG_META:
                    meta = _unjson(record.metadata)
                elif record.name == EPISODE_META:
                    episodes.append(_unjson(record.metadata))
    except Exception as err:  # the mcap reader raises many kinds on damaged input
        raise _unreadable(path, err) from None
    _check_is_ours(path, meta)
    return meta, episodes


def read_log(path: Path) -> LogContents:
    """Decode a crs_mujoco MCAP log. A truncated, corrupt or foreign file, or one whose
    CRCs (chunks, attachments, data and summary sections) no longer match, raises LogError."""
    import io

    from mcap.reader import make_reader

    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    try:
        data = path.read_bytes()
        check_crcs(path, data)
        with io.BytesIO(data) as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise LogError(f"{path}: the MCAP file has no summary section (was it truncated?)")
            schemas = {
                ch.topic: summary.schemas[ch.schema_id].name for ch in summary.channels.values()
            }
            meta: dict[str, Any] = {}
            episodes: list[dict[str, Any]] = []
            embedded = None
            for record in reader.iter_metadata():
                if record.name == LOG_META:
                    meta = _unjson(record.metadata)
                elif record.name == EPISODE_META:
                    episodes.append(_unjson(record.metadata))
                elif record.name == layout.METADATA and layout.METADATA_KEY in record.metadata:
                    embedded = json.loads(record.metadata[layout.METADATA_KEY])
            attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
            starts = [int(e["start_time_ns"]) for e in episodes]
            per_episode: list[list[dict]] = [[] for _ in episodes]
            raw: list[list[bytes]] = [[] for _ in episodes]
            times: list[dict[str, list[int]]] = [
                {topic: [] for topic in STEP_TOPICS} for _ in episodes
            ]
            tf: list[dict[str, list]] = [{} for _ in episodes]
            log_events: list[tuple[int, int, str]] = []
            count = 0
            last_time = -1
            for _schema, channel, message in reader.iter_messages(log_time_order=False):
                count += 1
                if message.log_time < last_time:
                    raise LogError(f"{path}: log times go backwards at message {count}")
                last_time = message.log_time
                if channel.topic == "/metrics":
                    m = json.loads(message.data)
                    index = m.get("episode_index") if isinstance(m, dict) else None
                    if type(index) is not int or not 0 <= index < len(episodes):
                        raise LogError(
                            f"{path}: /metrics message {count} has episode_index {index!r}: "
                            f"expected 0..{len(episodes) - 1}, one of the file's episodes"
                        )
                    per_episode[index].append(m)
                    raw[index].append(bytes(message.data))
                    times[index]["/metrics"].append(message.log_time)
                elif channel.topic == "/scene":
                    index = _episode_at(path, starts, episodes, message.log_time)
                    times[index]["/scene"].append(message.log_time)
                elif channel.topic == "/tf":
                    index = _episode_at(path, starts, episodes, message.log_time)
                    times[index]["/tf"].append(message.log_time)
                    decoded = FrameTransforms.FromString(message.data)
                    for tr in decoded.transforms:
                        tf[index].setdefault(tr.child_frame_id, []).append(
                            (tr.translation.x, tr.translation.y)
                        )
                elif channel.topic == "/events":
                    decoded = Log.FromString(message.data)
                    log_events.append((message.log_time, decoded.level, decoded.message))
    except LogError:
        raise
    except Exception as err:  # the mcap reader raises many kinds on damaged input
        raise _unreadable(path, err) from None
    _check_is_ours(path, meta)
    try:
        traces = [_trace_from_metrics(e, msgs) for e, msgs in zip(episodes, per_episode)]
    except (KeyError, TypeError, ValueError, IndexError) as err:
        raise LogError(
            f"{path}: /metrics messages are not what crs_mujoco writes ({err!r})"
        ) from None
    return LogContents(
        path=path,
        meta=meta,
        episodes=episodes,
        traces=traces,
        tf_positions=[{k: np.array(v) for k, v in d.items()} for d in tf],
        events=log_events,
        attachments=attachments,
        schemas=schemas,
        message_count=count,
        layout=embedded,
        metrics=raw,
        times=times,
    )


def _episode_at(path: Path, starts: list[int], episodes: list[dict], time_ns: int) -> int:
    """Index of the episode whose time range holds `time_ns` (`starts`: their start times)."""
    i = bisect.bisect_right(starts, time_ns) - 1
    if i < 0 or time_ns > episodes[i]["end_time_ns"]:
        raise LogError(
            f"{path}: a message at {time_ns} ns lies outside every episode's time range "
            "(the crs_mujoco.episode records' start_time_ns to end_time_ns)"
        )
    return i


def summarize_log(
    contents: LogContents, resimulated: Sequence[dict[str, Any]] | None = None
) -> dict[str, Any]:
    """Episodes, steps and outcomes of a decoded log: from its metadata, or, given
    `resimulated` (per episode its "steps" and "outcome" as the re-simulation found
    them: `verify.Verification.episodes`), from the re-simulation. "source" says which."""
    per_episode = []
    for i, e in enumerate(contents.episodes):
        found = resimulated[i] if resimulated is not None else e
        per_episode.append(
            {
                "index": i,
                "labels": e.get("labels", {}),
                "steps": int(found["steps"]),
                "outcome": found["outcome"],
            }
        )
    outcomes: dict[str, int] = {}
    for e in per_episode:
        outcomes[e["outcome"]] = outcomes.get(e["outcome"], 0) + 1
    return {
        "file": str(contents.path),
        "source": "metadata" if resimulated is None else "re-simulation",
        "episodes": len(per_episode),
        "steps": sum(e["steps"] for e in per_episode),
        "messages": contents.message_count,
        "outcomes": outcomes,
        "labels": contents.meta.get("labels", {}),
        "per_episode": per_episode,
    }


def iter_log_files(paths: Sequence[Path]) -> Iterator[Path]:
    """MCAP files among `paths` (a folder contributes its `*.mcap`, recursively)."""
    for p in map(Path, paths):
        if p.is_dir():
            yield from sorted(p.rglob("*.mcap"))
        else:
            yield p


def _ages(pursuers: list[dict], evaders: list[str]) -> np.ndarray | None:
    """(NP, NE) int64 ages of a frame's links (-1 where missing); None for a log written
    before ages were recorded."""
    links = [a["evaders"][ev] for a in pursuers for ev in evaders]
    if not links or "age" not in links[0]:
        return None
    ages = [-1 if link["age"] is None else link["age"] for link in links]
    return np.array(ages, dtype=np.int64).reshape(len(pursuers), len(evaders))
