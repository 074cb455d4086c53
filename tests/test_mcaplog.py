"""MCAP episode logs (`crs_mujoco.record.mcap`): what is written, read back, verified.

The logs are read here with the `mcap` library's own readers and the Foxglove protobuf
classes, not only with `read_log`, and `/metrics` is validated against its JSON Schema,
so a file that only our reader accepts fails.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory

from crs_mujoco.cli import main
from crs_mujoco.game import core
from crs_mujoco.game.config import EnvConfig
from crs_mujoco.game.sensor import DELAYED, FRESH, MISSING
from crs_mujoco.record.mcap import layout as mcap_layout
from crs_mujoco.record.mcap import scene as mcap_scene
from crs_mujoco.record.mcap import writer as mcap_writer
from crs_mujoco.record.mcap.reader import LogError, read_log
from crs_mujoco.record.mcap.selection import LogSelection
from crs_mujoco.record.mcap.verify import verify_log
from crs_mujoco.record.mcap.writer import write_log
from crs_mujoco.record.trace import EpisodeRecorder, EpisodeTrace
from crs_mujoco.sim.batched import BatchedPursuit

CONFIG = EnvConfig(
    arena_size=(30, 30),
    n_pursuers=2,
    n_evaders=2,
    rc=4,
    rd=9,
    tau=2,
    max_steps=40,
    boundary="wall",
    pursuer_mask="halfplane",
    evader_mask="halfplane",
)


def _play(config: EnvConfig = CONFIG, episodes: int = 3, seed: int = 3):
    """Rule pursuers against random evaders; returns (traces, per-step env infos by trace)."""
    env = BatchedPursuit(config, 2)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    recorder = EpisodeRecorder(lambda b, ep: ep < 2, lambda b, ep: {"env": b})
    recorder.start(env)
    raw: dict[tuple[int, int], list] = {}
    while len(recorder.finished) < episodes:
        obs = env.obs
        pa, _ = env.rule_actions()
        allowed = obs.evader_mask.astype(bool)
        ea = np.array(
            [
                [rng.choice(np.flatnonzero(allowed[b, k])) for k in range(allowed.shape[1])]
                for b in range(2)
            ]
        )
        result = env.step(pa, ea)
        for b in range(2):
            key = (b, int(result.info["episode"][b]))
            raw.setdefault(key, []).append(
                (
                    result.info["pursuer_pos"][b].copy(),
                    result.info["evader_pos"][b].copy(),
                    result.pursuer_reward[b].copy(),
                    result.evader_reward[b].copy(),
                )
            )
        recorder.record(env, obs, pa, ea, result)
    traces = recorder.pop_finished()[:episodes]
    return traces, [raw[(tr.labels["env"], tr.episode)] for tr in traces]


@pytest.fixture(scope="module")
def played():
    return _play()


@pytest.fixture(scope="module")
def log_path(played, tmp_path_factory):
    traces, _ = played
    path = tmp_path_factory.mktemp("logs") / "episodes.mcap"
    write_log(
        path, traces, {"phase": "test"}, {"versions": {"crs-mujoco": "x"}, "git_revision": "abc"}
    )
    return path


def test_schemas_encodings_and_summary_follow_the_mcap_and_foxglove_specs(log_path):
    with log_path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
    assert header.library == "crs_mujoco"
    channels = {c.topic: c for c in summary.channels.values()}
    assert set(channels) == {"/scene", "/tf", "/metrics", "/events"}
    names = {t: summary.schemas[c.schema_id].name for t, c in channels.items()}
    assert names == {
        "/scene": "foxglove.SceneUpdate",
        "/tf": "foxglove.FrameTransforms",
        "/events": "foxglove.Log",
        "/metrics": "crs_mujoco.Metrics",
    }
    for topic in ("/scene", "/tf", "/events"):
        assert channels[topic].message_encoding == "protobuf"
        assert summary.schemas[channels[topic].schema_id].encoding == "protobuf"
    assert channels["/metrics"].message_encoding == "json"
    assert summary.schemas[channels["/metrics"].schema_id].encoding == "jsonschema"
    assert summary.statistics.message_count > 0
    assert summary.chunk_indexes and all(c.compression == "zstd" for c in summary.chunk_indexes)
    assert all(c.message_index_offsets for c in summary.chunk_indexes)


def test_positions_and_rewards_read_back_with_the_mcap_reader_and_protobuf_decoders(
    played, log_path
):
    traces, raw = played
    with log_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        tf = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/tf"])]
    with log_path.open("rb") as f:
        metrics = [
            json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=["/metrics"])
        ]
    assert len(tf) == len(metrics) == sum(len(tr.frames) for tr in traces)
    row = 0
    for i, steps in enumerate(raw):
        row += 1  # t = 0
        for t, (p_pos, e_pos, p_rew, e_rew) in enumerate(steps, start=1):
            msg, m = tf[row], metrics[row]
            # decoded through the schema embedded in the file, as another reader would
            assert type(msg).DESCRIPTOR.full_name == FrameTransforms.DESCRIPTOR.full_name
            poses = {
                tr.child_frame_id: (tr.translation.x, tr.translation.y) for tr in msg.transforms
            }
            for j in range(CONFIG.n_pursuers):
                assert poses[f"pursuer_{j}"] == tuple(map(float, p_pos[j]))
                assert (m[f"pursuer_{j}"]["x"], m[f"pursuer_{j}"]["y"]) == tuple(p_pos[j])
                assert m[f"pursuer_{j}"]["reward"]["total"] == p_rew[j]
            for k in range(CONFIG.n_evaders):
                assert poses[f"evader_{k}"] == tuple(map(float, e_pos[k]))
                assert m[f"evader_{k}"]["reward"]["total"] == e_rew[k]
            assert m["t"] == t and m["episode_index"] == i
            row += 1


def _key_paths(value, at: str = "") -> set[str]:
    if not isinstance(value, dict):
        return {at}
    return set().union(*(_key_paths(v, f"{at}.{k}" if at else k) for k, v in value.items()))


def test_the_metrics_table_of_docs_logs_md_lists_exactly_the_keys_a_log_holds(log_path):
    """docs/logs.md's /metrics table had drifted from the files' keys."""
    import re
    from pathlib import Path

    from crs_mujoco.game.sensor import REGIMES

    with log_path.open("rb") as f:
        messages = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(["/metrics"])]
    pursuers, evaders = {"pursuer_0", "pursuer_1"}, {"evader_0", "evader_1"}
    logged = set()
    for m in messages:
        for path in _key_paths(m):
            parts = path.split(".")
            side = [p for p in parts if p in pursuers or p in evaders]
            for p in side:
                parts[parts.index(p)] = "<pursuer>" if p in pursuers else "<evader>"
            logged.add(".".join(parts))
    both = {k.partition(".")[2] for k in logged if k.startswith("<pursuer>.")} & {
        k.partition(".")[2] for k in logged if k.startswith("<evader>.")
    }
    logged = {k for k in logged if k.partition(".")[2] not in both} | {f"<agent>.{k}" for k in both}
    text = (Path(__file__).parent.parent / "docs" / "logs.md").read_text()
    section = text.split("### `/metrics` messages", 1)[1].split("**Time.**", 1)[0]
    rows = [line.split("|")[1] for line in section.splitlines() if line.startswith("| `")]
    documented = {key for cell in rows for key in re.findall(r"`([^`]+)`", cell)}
    assert documented == logged
    assert all(f"`{name}`" in section for name in core.OUTCOME_NAMES + REGIMES)


def test_reward_total_is_the_sum_of_its_logged_terms(log_path):
    contents = read_log(log_path)
    for trace in contents.traces:
        for step in trace.steps:
            total = sum(step.pursuer_terms.values())
            np.testing.assert_array_equal(step.pursuer_reward, total)
            np.testing.assert_array_equal(step.evader_reward, sum(step.evader_terms.values()))


def test_metrics_messages_validate_against_their_json_schema(log_path):
    jsonschema = pytest.importorskip("jsonschema")
    with log_path.open("rb") as f:
        reader = make_reader(f)
        for schema, _, message in reader.iter_messages(topics=["/metrics"]):
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))


def test_log_times_never_go_backwards_and_episodes_do_not_overlap(log_path):
    with log_path.open("rb") as f:
        messages = [m for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    times = [m.log_time for m in messages]
    assert all(m.publish_time == m.log_time for m in messages)
    assert times == sorted(times) and times[0] == 0
    # the stream reader walks the records in file order, checking CRCs
    with log_path.open("rb") as f:
        records = StreamReader(f, validate_crcs=True).records
        stream_times = [r.log_time for r in records if type(r).__name__ == "Message"]
    assert stream_times == times
    episodes = read_log(log_path).episodes
    for a, b in zip(episodes, episodes[1:]):
        assert a["end_time_ns"] < b["start_time_ns"]
    period = episodes[0]["period_ns"]
    assert period == round(mcap_writer.control_period_s(CONFIG) * 1e9)
    assert episodes[0]["end_time_ns"] == episodes[0]["steps"] * period


def test_metadata_and_attachments_describe_the_run(log_path, played):
    contents = read_log(log_path)
    meta = contents.meta
    assert meta["labels"] == {"phase": "test"}
    assert meta["git_revision"] == "abc" and meta["versions"] == {"crs-mujoco": "x"}
    assert "time_epoch" in meta
    for entry, trace in zip(contents.episodes, played[0]):
        assert EnvConfig.from_dict(entry["config"]) == CONFIG
        assert (entry["seed_entropy"], entry["seed_key"], entry["episode"]) == (
            trace.seed_entropy,
            trace.seed_key,
            trace.episode,
        )
        assert entry["outcome"] == trace.outcome and entry["steps"] == trace.length
    media, xml = contents.attachments["model.xml"]
    assert media == "application/xml"
    model = mujoco.MjModel.from_xml_string(xml.decode())
    assert model.nbody >= 1 + CONFIG.n_pursuers + CONFIG.n_evaders
    media, cfg = contents.attachments["config.json"]
    assert media == "application/json"
    assert json.loads(cfg)["configs"] == [CONFIG.to_dict()]
    # the Foxglove layout of the log's config (tests/test_foxglove_layout.py checks its paths)
    expected = mcap_layout.sdk_layout(mcap_layout.foxglove_layout(CONFIG))
    assert mcap_layout.read_layout(log_path) == expected


def test_scene_draws_rings_links_by_regime_stale_markers_and_trails(log_path, played):
    traces, _ = played
    with log_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        scenes = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/scene"])]
    frames = [f for tr in traces for f in tr.frames]
    assert len(scenes) == len(frames)
    seen_regimes = set()
    for scene, frame in zip(scenes, frames):
        assert type(scene).DESCRIPTOR.full_name == SceneUpdate.DESCRIPTOR.full_name
        entities = {e.id: e for e in scene.entities}
        assert entities["arena"].lines[0].type == LinePrimitive.LINE_LOOP
        for i in range(CONFIG.n_pursuers):
            if not frame.pursuer_in_play[i]:
                assert f"pursuer_{i}/sensor" not in entities
                continue
            sensor = entities[f"pursuer_{i}/sensor"]
            rings = [ln for ln in sensor.lines if ln.type == LinePrimitive.LINE_LOOP]
            radii = sorted(round(math.hypot(ln.points[0].x, ln.points[0].y), 6) for ln in rings)
            assert radii == [CONFIG.rc, CONFIG.rd]
            assert all(
                (ln.pose.position.x, ln.pose.position.y) == tuple(map(float, frame.pursuer_pos[i]))
                for ln in rings
            )
            links = [ln for ln in sensor.lines if ln.type == LinePrimitive.LINE_LIST]
            stale = list(sensor.spheres)
            n_links = 0
            for k in range(CONFIG.n_evaders):
                if not frame.evader_in_play[k]:
                    continue
                regime = int(frame.regime[i, k])
                seen_regimes.add(regime)
                link = links[n_links]
                n_links += 1
                colour = (link.color.r, link.color.g, link.color.b, link.color.a)
                assert colour == pytest.approx(mcap_scene.LINK_RGBA[regime])
                assert (link.points[1].x, link.points[1].y) == tuple(
                    map(float, frame.evader_pos[k])
                )
                if regime == DELAYED:
                    marker = stale.pop(0)
                    assert (marker.pose.position.x, marker.pose.position.y) == tuple(
                        map(float, frame.perceived_pos[i, k])
                    )
                    n_links += 1  # the thin stale -> true line
            assert not stale
        if frame.t >= 2:
            assert len(entities["pursuer_0"].lines[0].points) == min(frame.t, 20) + 1
    assert {FRESH, DELAYED, MISSING} <= seen_regimes, "the test episodes should show every regime"


def test_events_log_captures_and_episode_ends(log_path, played):
    traces, _ = played
    contents = read_log(log_path)
    texts = [text for _, _, text in contents.events]
    assert sum("start" in t for t in texts) == len(traces)
    ends = [t for t in texts if " end: " in t]
    assert [t.split(" end: ")[1].split(" after")[0] for t in ends] == [tr.outcome for tr in traces]
    captures = sum(int(s.captured.sum()) for tr in traces for s in tr.steps)
    assert sum("captured by" in t for t in texts) == captures > 0
    assert all(level in (Log.DEBUG, Log.INFO, Log.WARNING) for _, level, _ in contents.events)


def test_read_log_rebuilds_the_traces(log_path, played):
    traces = read_log(log_path).traces
    assert len(traces) == len(played[0]) > 0
    for got, want in zip(traces, played[0], strict=True):
        assert got.config == want.config and got.length == want.length
        assert len(got.frames) == len(want.frames) and len(got.steps) == len(want.steps) > 0
        for a, b in zip(got.frames, want.frames, strict=True):
            for name in ("pursuer_pos", "evader_pos", "regime", "perceived_pos", "evader_captured"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        for a, b in zip(got.steps, want.steps, strict=True):
            for name in ("pursuer_action", "evader_mask", "pursuer_reward", "evader_blocked"):
                np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
            assert a.outcome == b.outcome


# ---------------------------------------------------------------- verify


def test_verify_finds_no_divergence_on_a_fresh_log(log_path):
    assert verify_log(read_log(log_path)) == []


def _tampered(trace: EpisodeTrace, **changes) -> EpisodeTrace:
    import dataclasses

    steps = list(trace.steps)
    frames = list(trace.frames)
    if "reward" in changes:
        t = changes["reward"]
        reward = steps[t].pursuer_reward.copy()
        reward[0] += 1e-9
        steps[t] = dataclasses.replace(steps[t], pursuer_reward=reward)
    if "position" in changes:
        t = changes["position"]
        pos = frames[t].evader_pos.copy()
        pos[0, 0] += 1
        frames[t] = dataclasses.replace(frames[t], evader_pos=pos)
    if "action" in changes:
        t = changes["action"]
        action = steps[t].pursuer_action.copy()
        action[0] = (action[0] + 1) % 9
        steps[t] = dataclasses.replace(steps[t], pursuer_action=action)
    return EpisodeTrace(
        trace.config, trace.seed_entropy, trace.seed_key, trace.episode, frames, steps, trace.labels
    )


@pytest.mark.parametrize(
    "change, what",
    [
        ({"reward": 3}, "pursuer rewards"),
        ({"position": 5}, "evader positions"),
        ({"action": 1}, "positions"),
    ],
)
def test_verify_finds_a_tampered_log(played, tmp_path, change, what):
    traces, _ = played
    path = write_log(tmp_path / "bad.mcap", [traces[0], _tampered(traces[1], **change)])
    found = verify_log(read_log(path))
    assert found, "a tampered log must diverge"
    assert all(d.episode == 1 for d in found)
    assert any(what in d.what for d in found)
    first = min(d.t for d in found)
    t_changed = next(iter(change.values())) + (1 if "action" in change or "reward" in change else 0)
    assert first == t_changed


def test_verify_finds_a_wrong_seed(played, tmp_path):
    trace = played[0][0]
    wrong = EpisodeTrace(
        trace.config,
        trace.seed_entropy + 1,
        trace.seed_key,
        trace.episode,
        trace.frames,
        trace.steps,
    )
    found = verify_log(read_log(write_log(tmp_path / "seed.mcap", [wrong])))
    assert found and found[0].t == 0


def _rewrite(src, dst, message=None, metadata=None):
    """Copy the log `src` to `dst` record by record, as someone editing a file would
    (the copy's CRCs are right): `message(topic, log_time, data)` returns the messages
    to write in its place (none drops it, two duplicate it); `metadata(name, values)`
    returns the record's new values."""
    from mcap.writer import CompressionType, Writer

    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        records = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
        messages = [(ch.topic, m) for _, ch, m in reader.iter_messages(log_time_order=False)]
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile="", library="crs_mujoco")
        schemas = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()
        }
        channels = {
            ch.topic: w.register_channel(ch.topic, ch.message_encoding, schemas[ch.schema_id])
            for ch in summary.channels.values()
        }
        for topic, m in messages:
            for data in message(topic, m.log_time, m.data) if message else [m.data]:
                w.add_message(channels[topic], m.log_time, data, m.publish_time, m.sequence)
        for r in records:
            values = dict(r.metadata)
            w.add_metadata(r.name, metadata(r.name, values) if metadata else values)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()
    return dst


def _metrics_edit(episode, keep):
    """A `message` edit of `_rewrite` that passes episode's `/metrics` frame t through
    `keep(t, data) -> [data...]` and leaves the rest alone."""

    def edit(topic, log_time, data):
        if topic != "/metrics" or json.loads(data)["episode_index"] != episode:
            return [data]
        return keep(json.loads(data)["t"], data)

    return edit


def _episode_meta(episode, **changes):
    def edit(name, values):
        if name == "crs_mujoco.episode" and values["index"] == str(episode):
            values.update(
                {k: json.dumps(v) if not isinstance(v, str) else v for k, v in changes.items()}
            )
        return values

    return edit


def _mask_edit(t_edit):
    def keep(t, data):
        if t != t_edit:
            return [data]
        m = json.loads(data)
        m["pursuer_0"]["mask"] = [1 - v for v in m["pursuer_0"]["mask"]]
        return [json.dumps(m).encode()]

    return keep


def _scene_drop(start_ns, period_ns, t_drop):
    def edit(topic, log_time, data):
        return [] if topic == "/scene" and log_time == start_ns + t_drop * period_ns else [data]

    return edit


def _after(t_last):
    """Drops every message of episode 2 after frame t_last (what a cut file holds)."""

    def edit(topic, log_time, data):
        if topic == "/events":
            return [data]
        return [] if log_time > EP2["start"] + t_last * EP2["period"] else [data]

    return edit


EP2: dict = {}
"""Episode 2 of the fixture log (35 steps): its start and period (ns), set by the test."""


@pytest.mark.parametrize(
    "edit, says",
    [
        (
            {"message": _metrics_edit(2, lambda t, d: [d] if t <= 20 else [])},
            [
                "episode 2: metadata steps: logged 35, re-simulated 20 (not ended at t = 20",
                "episode 2: metadata outcome: logged captured_all, re-simulated running",
            ],
        ),
        (
            {"message": _metrics_edit(2, lambda t, d: [d] if t < 35 else [])},
            ["episode 2: metadata steps: logged 35, re-simulated 34 (not ended at t = 34"],
        ),
        (
            {"message": _after(20)},
            ["episode 2: metadata steps: logged 35, re-simulated 20 (not ended at t = 20"],
        ),
        (
            {"message": _metrics_edit(2, lambda t, d: [d, d] if t == 5 else [d])},
            [
                "episode 2, t=6: /metrics frames (each step from t = 0 once, in order): "
                "logged t = 5 again after t = 5, expected t = 6"
            ],
        ),
        (
            {"message": _metrics_edit(2, lambda t, d: [] if t in (7, 8) else [d])},
            [
                "episode 2, t=7: /metrics frames (each step from t = 0 once, in order): "
                "logged t = 9 after t = 6, expected t = 7 (t = 7-8 missing)"
            ],
        ),
        ({"message": _metrics_edit(1, _mask_edit(4))}, ["episode 1, t=4: /metrics pursuer_0.mask"]),
        (
            {"message": _metrics_edit(1, lambda t, d: [] if t == 0 else [d])},
            [
                "episode 1, t=0: /metrics frames (each step from t = 0 once, in order): "
                "logged t = 1 first, expected t = 0"
            ],
        ),
        (
            {"message": _metrics_edit(1, lambda t, d: [])},
            ["episode 1, t=0: /metrics frames: logged none, expected t = 0 onwards"],
        ),
        (
            {"metadata": _episode_meta(2, outcome="timeout")},
            ["episode 2: metadata outcome: logged timeout, re-simulated captured_all"],
        ),
        (
            {"metadata": _episode_meta(2, steps=40)},
            ["episode 2: metadata steps: logged 40, re-simulated 35"],
        ),
        (
            {"metadata": _episode_meta(0, end_time_ns=17_000_000_005)},
            ["episode 0: metadata end_time_ns: logged 17000000005, re-simulated 17000000000"],
        ),
        (
            {"metadata": lambda name, v: {**v, "episodes": "2"} if name == "crs_mujoco.log" else v},
            ["the file: episodes in crs_mujoco.log: logged 2, records 3"],
        ),
    ],
    ids=[
        "metrics-after-20",
        "last-frame",
        "all-after-20",
        "duplicate",
        "gap",
        "mask",
        "first-frame",
        "no-frames",
        "outcome",
        "steps",
        "end-time",
        "episode-count",
    ],
)
def test_verify_fails_an_edited_or_incomplete_log_naming_what_is_wrong(
    log_path, tmp_path, edit, says
):
    """A log with frames removed (after t = 20, or only the last), a frame twice, a frame
    edited, or metadata saying another outcome or length verified as 'match exactly'."""
    contents = read_log(log_path)
    assert [e["steps"] for e in contents.episodes] == [17, 16, 35]  # the fixture's
    EP2.update(
        start=contents.episodes[2]["start_time_ns"], period=contents.episodes[2]["period_ns"]
    )
    found = verify_log(read_log(_rewrite(log_path, tmp_path / "edited.mcap", **edit)))
    text = [str(d) for d in found]
    for said in says:
        assert any(line.startswith(said) for line in text), (said, text)


def test_verify_fails_a_log_missing_a_scene_message(log_path, tmp_path):
    contents = read_log(log_path)
    e = contents.episodes[1]
    path = _rewrite(
        log_path, tmp_path / "scene.mcap", _scene_drop(e["start_time_ns"], e["period_ns"], 3)
    )
    found = [str(d) for d in verify_log(read_log(path))]
    assert found == [
        "episode 1, t=3: /scene messages (one per frame, at start + t x period): logged "
        f"{e['start_time_ns'] + 4 * e['period_ns']} ns, expected "
        f"{e['start_time_ns'] + 3 * e['period_ns']} ns"
    ]


def test_an_unedited_copy_verifies_and_reports_the_re_simulation(log_path, tmp_path):
    from crs_mujoco.record.mcap.verify import verify

    result = verify(read_log(_rewrite(log_path, tmp_path / "copy.mcap")))
    assert result.matches and result.count == 0
    assert result.episodes == [
        {"steps": e["steps"], "outcome": e["outcome"]} for e in read_log(log_path).episodes
    ]


def test_a_cut_short_episode_that_says_so_verifies(played, tmp_path):
    import dataclasses

    trace = played[0][2]
    cut = dataclasses.replace(trace, frames=trace.frames[:11], steps=trace.steps[:10])
    assert cut.outcome == "running"
    contents = read_log(write_log(tmp_path / "cut.mcap", [cut]))
    assert contents.episodes[0]["steps"] == 10 and verify_log(contents) == []


def test_replay_verify_reports_the_re_simulated_outcome_not_the_edited_one(
    log_path, tmp_path, capsys
):
    path = _rewrite(
        log_path, tmp_path / "edited.mcap", metadata=_episode_meta(2, outcome="timeout")
    )
    out = tmp_path / "report.json"
    assert main(["replay", str(path), "--verify", "--json", str(out)]) == 1
    text = capsys.readouterr().out
    assert "outcomes: captured_all 3" in text and "timeout" in text.split("DIVERGES")[1]
    (entry,) = json.loads(out.read_text())["files"]
    assert entry["source"] == "re-simulation" and entry["outcomes"] == {"captured_all": 3}
    assert entry["verified"] is False and entry["per_episode"][2]["outcome"] == "captured_all"
    # without --verify the summary is the metadata's, and says so
    assert main(["replay", str(path), "--json", str(out)]) == 0
    (entry,) = json.loads(out.read_text())["files"]
    assert entry["source"] == "metadata" and entry["outcomes"] == {"captured_all": 2, "timeout": 1}


@pytest.mark.parametrize("value", ["0", "-1"])
def test_max_divergences_below_one_is_refused(log_path, tmp_path, value):
    """--max-divergences 0 printed 'match exactly' and exited 0 on a tampered file."""
    edited = _rewrite(log_path, tmp_path / "e.mcap", metadata=_episode_meta(0, steps=3))
    with pytest.raises(
        SystemExit, match=f"--max-divergences={value} is invalid: expected an integer >= 1"
    ):
        main(["replay", str(edited), "--verify", "--max-divergences", value])
    with pytest.raises(ValueError, match="limit=0 is invalid"):
        verify_log(read_log(edited), limit=0)
    assert main(["replay", str(edited), "--verify", "--max-divergences", "1"]) == 1


# ---------------------------------------------------------------- bad files


def test_truncated_corrupt_and_foreign_files_give_a_clear_error(log_path, tmp_path):
    data = log_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(LogError, match="truncated or corrupt|no summary"):
        read_log(cut)
    garbled = bytearray(data)
    garbled[len(data) // 3 : len(data) // 3 + 64] = bytes(64)
    bad = tmp_path / "garbled.mcap"
    bad.write_bytes(bytes(garbled))
    with pytest.raises(LogError, match="garbled.mcap"):
        contents = read_log(bad)
        # a hit inside compressed data fails the read; elsewhere verify must notice
        assert verify_log(contents), "corrupted content must not verify"
        raise LogError(f"{bad}: read, but diverges")
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file")
    with pytest.raises(LogError, match="not a readable MCAP log"):
        read_log(text)
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "missing.mcap")


def test_a_log_of_another_tool_is_refused(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        w.finish()
    with pytest.raises(LogError, match="not a crs_mujoco log"):
        read_log(path)


def test_one_team_size_per_file(played, tmp_path):
    other = _play(EnvConfig(arena_size=(30, 30), max_steps=10), episodes=1)[0]
    with pytest.raises(ValueError, match="one team size per file"):
        write_log(tmp_path / "mixed.mcap", [played[0][0], other[0]])
    assert not list(tmp_path.glob("*.mcap")), "a failed write leaves no file"
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_log_write_past_the_file_size_limit_names_the_file_and_keeps_the_old_one(
    played, log_path, tmp_path
):
    import errno
    import shutil

    from test_temporaries import file_size_limit

    path = tmp_path / "episodes.mcap"
    shutil.copy(log_path, path)
    before = path.read_bytes()
    with file_size_limit(4_000), pytest.raises(OSError) as caught:
        write_log(path, played[0])
    assert caught.value.errno == errno.EFBIG and caught.value.filename == str(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["episodes.mcap"], "no temporary is left"


def test_the_background_writer_reports_a_failed_write_as_the_oserror_naming_the_file(
    played, tmp_path
):
    """It raised a RuntimeError carrying the writer's traceback (a traceback at the CLI)."""
    import errno

    from test_temporaries import file_size_limit

    from crs_mujoco.record.mcap.background import BackgroundWriter

    path = tmp_path / "test" / "run000-ep000000.mcap"
    with file_size_limit(4_000):  # the writer process, started here, inherits the limit
        writer = BackgroundWriter()
    try:
        writer.submit((str(path), "x.mcap", {}, {}, 20, played[0][2], True))
        with pytest.raises(OSError) as caught:
            list(writer.results(wait=True))
    finally:
        writer.close()
    assert caught.value.errno == errno.EFBIG and caught.value.filename == str(path)
    assert not path.parent.exists() or not list(path.parent.iterdir())


# ---------------------------------------------------------------- selection


@pytest.mark.parametrize(
    "spec, phase, wanted",
    [
        ("test:0", "test", [0]),
        ("3", "test", [3]),
        ("train:2-4", "train", [2, 3, 4]),
        ("train:0-9/4", "train", [0, 4, 8]),
        ("train:all", "train", list(range(12))),
        ("train:all/5", "train", [0, 5, 10]),
        ("none", "test", []),
        ("train:1,test:0-1", "test", [0, 1]),
    ],
)
def test_log_selection_picks_exactly_the_episodes_it_names(spec, phase, wanted):
    sel = LogSelection.parse(spec)
    assert [e for e in range(12) if sel.wants(phase, 0, e)] == wanted
    other = "train" if phase == "test" else "test"
    if spec in ("3", "test:0", "train:2-4", "train:0-9/4", "train:all", "train:all/5"):
        assert not any(sel.wants(other, 0, e) for e in range(12))


@pytest.mark.parametrize(
    "spec, message",
    [
        ("eval:0", "phase 'eval'"),
        ("test:x", "expected all, all/S, N, A-B"),
        ("test:5-2", "expected all, all/S, N, A-B"),
        ("train:0-9/0", "expected all, all/S, N, A-B"),
        ("train:all/0", "expected all, all/S, N, A-B"),
        ("-1", "expected all, all/S, N, A-B"),
    ],
)
def test_bad_log_selection_names_the_item(spec, message):
    with pytest.raises(ValueError, match=message):
        LogSelection.parse(spec)


def test_log_runs_restricts_the_runs():
    sel = LogSelection.parse("test:0", "1,3")
    assert [r for r in range(5) if sel.wants("test", r, 0)] == [1, 3]
    with pytest.raises(ValueError, match="--log-runs"):
        LogSelection.parse("test:0", "one")


# ---------------------------------------------------------------- wired into train / eval / replay

SMALL_RUN = [
    "--preset",
    "smoke",
    "--set",
    "env.arena_size=[30,30]",
    "--set",
    "env.max_steps=25",
    "--set",
    "dqn.learning_starts=20",
    "--set",
    "dqn.hidden=[16]",
    "--episodes",
    "6",
    "--test-episodes",
    "3",
    "--seeds",
    "2",
    "--quiet",
]


@pytest.mark.slow
def test_train_logs_the_selected_episodes_and_replay_verifies_them(tmp_path, capsys):
    out = tmp_path / "run"
    main(["train", *SMALL_RUN, "--log-episodes", "train:0-5/5,test:1", "--out", str(out)])
    index = json.loads((out / "logs" / "index.json").read_text())
    files = sorted(e["file"] for e in index["files"])
    assert files == sorted(
        f"{phase}/run{r:03d}-ep{e:06d}.mcap"
        for r in range(2)
        for phase, e in (("train", 0), ("train", 5), ("test", 1))
    )
    import csv

    with (out / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    for entry in index["files"]:
        (ep,) = entry["episodes"]
        phase = entry["phase"]
        row = next(
            r
            for r in rows
            if r["phase"] == phase
            and int(r["run"]) == ep["run"]
            and int(r["episode"]) == ep["episode"]
        )
        assert int(row["length"]) == ep["steps"]
        assert (row["outcome"]) == ep["outcome"]
    meta = read_log(out / "logs" / "test" / "run001-ep000001.mcap").meta
    assert meta["labels"]["run"]["seeds"] == [0, 1] and meta["labels"]["phase"] == "test"
    assert meta["labels"]["run_dir"] == str(out) and "git_revision" in meta
    capsys.readouterr()
    assert main(["replay", str(out / "logs"), "--verify", "--json", str(tmp_path / "r.json")]) == 0
    text = capsys.readouterr().out
    assert text.count("match exactly") == 6
    report = json.loads((tmp_path / "r.json").read_text())
    assert all(f["divergences"] == [] for f in report["files"])


@pytest.mark.slow
def test_eval_batch_layout_writes_one_file_with_every_selected_episode(tmp_path):
    out = tmp_path / "run"
    main(["train", *SMALL_RUN, "--log-episodes", "none", "--out", str(out)])
    assert not (out / "logs").exists()
    ev = tmp_path / "ev"
    main(
        [
            "eval",
            "--run",
            str(out),
            "--episodes",
            "4",
            "--pursuer-policy",
            "rule",
            "--log-episodes",
            "0-2",
            "--log-layout",
            "batch",
            "--out",
            str(ev),
            "--quiet",
        ]
    )
    (entry,) = json.loads((ev / "logs" / "index.json").read_text())["files"]
    assert entry["file"] == "test.mcap"
    got = sorted((e["run"], e["episode"]) for e in entry["episodes"])
    assert got == [(r, e) for r in range(2) for e in range(3)]
    contents = read_log(ev / "logs" / "test.mcap")
    assert len(contents.traces) == 6 and verify_log(contents) == []
    assert all(t.labels["pursuer_policy"] == "rule" for t in contents.traces)


def test_replay_reports_a_divergence_with_exit_status_1(played, tmp_path, capsys):
    traces, _ = played
    path = write_log(tmp_path / "bad.mcap", [_tampered(traces[0], reward=2)])
    assert main(["replay", str(path), "--verify"]) == 1
    assert "DIVERGES" in capsys.readouterr().out


def test_replay_of_a_broken_file_is_a_clear_error(tmp_path):
    path = tmp_path / "broken.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + bytes(100))
    with pytest.raises(SystemExit, match="error: .*broken.mcap"):
        main(["replay", str(path)])
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no .mcap files"):
        main(["replay", str(tmp_path / "empty")])


def test_outcome_names_are_logged_as_core_names(log_path):
    assert {e["outcome"] for e in read_log(log_path).episodes} <= set(core.OUTCOME_NAMES)


def test_background_writer_writes_the_same_bytes_as_writing_in_process(tmp_path):
    from crs_mujoco.learn.config import DQNConfig
    from crs_mujoco.learn.run import RunConfig
    from crs_mujoco.learn.trainer import Trainer
    from crs_mujoco.record.mcap.logger import EpisodeLogger

    run = RunConfig(
        env=CONFIG,
        dqn=DQNConfig(hidden=(8,), batch_size=8, buffer_size=100, learning_starts=10),
        evader_policy="rule",
        train_episodes=3,
        test_episodes=2,
        seeds=(0, 1),
    )
    written = {}
    for background in (False, True):
        folder = tmp_path / str(background)
        trainer = Trainer(run)
        logger = EpisodeLogger(
            folder, LogSelection.parse("train:1-2,test:all"), "batch", background=background
        )
        logger.attach(trainer)
        while trainer.advance():
            pass
        logger.close()
        written[background] = {p.name: p.read_bytes() for p in sorted(folder.glob("*.mcap"))}
        index = json.loads((folder / "index.json").read_text())
        assert [f["file"] for f in index["files"]] == ["test.mcap", "train.mcap"]
        assert len(index["files"][1]["episodes"]) == 4
    assert written[True] == written[False]


def test_scene_agents_take_the_mjcf_colours(log_path):
    from crs_mujoco.sim.mjcf import env_spec

    model = env_spec(CONFIG).compile()
    with log_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        _, _, _, scene = next(reader.iter_decoded_messages(topics=["/scene"]))
    entities = {e.id: e for e in scene.entities}
    for name in ("pursuer_0", "evader_1"):
        c = entities[name].spheres[0].color
        assert (c.r, c.g, c.b, c.a) == pytest.approx(tuple(model.geom(f"{name}/sphere").rgba))


def test_a_trace_survives_a_checkpoint_exactly(played, tmp_path):
    """The logger's checkpoint form of a trace (stacked columns) gives back the same
    trace: values, dtypes, python ints, and the same bytes once logged."""
    import dataclasses

    import torch

    from crs_mujoco.record.trace import trace_from_state, trace_state

    traces, _ = played
    cut = dataclasses.replace(traces[0], frames=traces[0].frames[:1], steps=[])  # just started
    for trace in (*traces, cut):
        torch.save(trace_state(trace), tmp_path / "state.pt")
        back = trace_from_state(torch.load(tmp_path / "state.pt", weights_only=False))
        assert back.config == trace.config and back.labels == trace.labels
        assert (back.seed_entropy, back.seed_key, back.episode) == (
            trace.seed_entropy,
            trace.seed_key,
            trace.episode,
        )
        for got, want in [*zip(back.frames, trace.frames), *zip(back.steps, trace.steps)]:
            for f in dataclasses.fields(want):
                a, b = getattr(got, f.name), getattr(want, f.name)
                if isinstance(b, dict):
                    assert a.keys() == b.keys()
                    assert all(np.array_equal(a[k], b[k]) and a[k].dtype == b[k].dtype for k in b)
                elif isinstance(b, int):
                    assert type(a) is int and a == b
                else:
                    assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        assert len(back.frames) == len(trace.frames) and len(back.steps) == len(trace.steps)
    write_log(tmp_path / "a.mcap", traces)
    write_log(tmp_path / "b.mcap", [trace_from_state(trace_state(t)) for t in traces])
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
