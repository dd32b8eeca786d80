"""Reads an automoma dataset with the tools its users have: DuckDB, polars, pyarrow, pandas,
HF datasets (LeRobot's loader), the mcap package and Foxglove's own protobuf classes
(foxglove-schemas-protobuf). Exits non-zero on the first failed check.

Usage: python3 dataset_check.py DATASET_DIR
"""

import glob
import importlib
import json
import os
import sys

import duckdb
import pandas as pd
import polars as pl
import pyarrow.parquet as pq
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader


def check(cond, what):
    if not cond:
        print(f"FAILED: {what}", file=sys.stderr)
        sys.exit(1)
    print(f"ok: {what}")


root = sys.argv[1]
os.chdir(root)
card = json.load(open("dataset.json"))
n_eps, n_steps = card["episodes"], card["steps"]
check(n_eps > 0, f"the card lists {n_eps} episodes and {n_steps} steps")

# DuckDB: the queries, on the files as they are.
db = duckdb.connect()
rows = db.execute("SELECT robot, count(*), avg(base_effort_m) FROM 'episodes.parquet' GROUP BY robot ORDER BY robot").fetchall()
check(sum(r[1] for r in rows) == n_eps, f"duckdb: episodes by robot {rows}")
# base_effort_m is the base's path length in the plane: recomputed from the steps it must agree.
effort = db.execute("""
  WITH s AS (SELECT episode_index, base_x_m - lag(base_x_m) OVER w AS dx, base_y_m - lag(base_y_m) OVER w AS dy
             FROM read_parquet('steps/*/*.parquet') WINDOW w AS (PARTITION BY episode_index ORDER BY frame_index)),
       p AS (SELECT episode_index, coalesce(sum(sqrt(dx * dx + dy * dy)), 0) AS path FROM s GROUP BY episode_index)
  SELECT count(*), max(abs(p.path - e.base_effort_m)) FROM p JOIN 'episodes.parquet' e USING (episode_index)""").fetchone()
check(effort[0] == n_eps and effort[1] < 1e-6, f"duckdb: base_effort_m is the base's path length (episodes, worst difference) {effort}")
steps = "read_parquet('steps/*/*.parquet')"
joined = db.execute(f"SELECT count(*), count(DISTINCT s.episode_index) FROM {steps} s JOIN 'episodes.parquet' e USING (episode_index)").fetchone()
check(joined == (n_steps, n_eps), f"duckdb: steps join episodes: {joined}")
bad = db.execute(
    f"""SELECT count(*) FROM (
          SELECT e.episode_index, e.length, min(s.frame_index) AS lo, max(s.frame_index) AS hi, count(*) AS n
          FROM {steps} s JOIN 'episodes.parquet' e USING (episode_index) GROUP BY e.episode_index, e.length)
        WHERE lo <> 0 OR hi <> n - 1 OR n <> length"""
).fetchone()[0]
check(bad == 0, "duckdb: every episode's steps are contiguous from 0 and as many as its length")
mismatch = db.execute(
    f"""SELECT count(*) FROM (
          SELECT action, coalesce(lead(state) OVER (PARTITION BY episode_index ORDER BY frame_index), state) AS next
          FROM {steps}) WHERE action <> next"""
).fetchone()[0]
check(mismatch == 0, "duckdb: every action equals the next step's state")
dt = db.execute(f"SELECT max(abs(s.timestamp_s - s.frame_index * e.dt_s)) FROM {steps} s JOIN 'episodes.parquet' e USING (episode_index)").fetchone()[0]
check(dt < 1e-9, "duckdb: timestamps are frame_index * dt_s")

# Renders: images as PNG bytes, point clouds as fixed-size arrays, every episode covered.
if "renders" in card["files"]:
    renders = "read_parquet('renders/*/*.parquet')"
    n_r, n_ep, bad_png = db.execute(f"SELECT count(*), count(DISTINCT episode_index), sum(CASE WHEN rgb_png[1:4] = '\\x89PNG'::BLOB THEN 0 ELSE 1 END) FROM {renders}").fetchone()
    check(n_ep == n_eps and bad_png == 0, f"duckdb: {n_r} rendered images over all {n_ep} episodes, all PNG")
    r = pl.read_parquet(sorted(glob.glob("renders/*/*.parquet"))[0])
    dt = r.schema["points"]
    check(isinstance(dt, pl.Array) and dt.inner == pl.Array(pl.Float32, 3), f"polars: points are {dt}")

# polars: types as documented.
ep = pl.read_parquet("episodes.parquet")
check(ep.height == n_eps and ep["valid"].all(), "polars: episodes read, all valid")
for f in sorted(glob.glob("steps/*/*.parquet")):
    s = pl.read_parquet(f)
    g = next(g for g in card["groups"] if f"steps/{g['name']}/" in f)
    n = len(g["joints"])
    check(s.schema["state"] == pl.Array(pl.Float32, n) and s.schema["ee_pose"] == pl.Array(pl.Float32, 7), f"polars: {f} state is Array(Float32, {n})")

# pyarrow: units and joint order in the key-value metadata.
meta = pq.read_metadata(sorted(glob.glob("steps/*/*.parquet"))[0]).metadata
cols = {c["name"]: c for c in json.loads(meta[b"automoma.columns"])}
check(cols["base_x_m"]["unit"] == "m" and cols["timestamp_s"]["unit"] == "s", "pyarrow: column units in the metadata")
check(json.loads(meta[b"automoma.joints"]) == card["groups"][0]["joints"], "pyarrow: joint order in the metadata")

# Assets: every path the episodes name is in the dataset.
for col in ["robot_description", "akr_urdf", "object_urdf", "scene_file"]:
    missing = [p for p in ep[col].unique().to_list() if not os.path.isfile(p)]
    check(not missing, f"assets: every {col} is in the dataset")
check(glob.glob("assets/**/LICENSE*", recursive=True), "assets: licences are shipped")

# LeRobot v3: pandas restores the task strings, HF datasets loads the frames.
if "lerobot" in card["files"]:
    for g in card["groups"]:
        lr = os.path.join("lerobot", g["name"])
        info = json.load(open(os.path.join(lr, "meta/info.json")))
        robot = len(g["joints"]) - g["object"]  # the robot's joints; then the gripper
        feats = info["features"]
        check(info["codebase_version"] == "v3.0" and feats["observation.state"]["shape"] == [robot + 1] and feats["action"]["shape"] == [robot + 1] and feats["observation.environment_state"]["shape"] == [g["object"] + 7], f"lerobot {g['name']}: info.json (state {robot} joints + gripper, environment {g['object']} + 7)")
        tasks = pd.read_parquet(os.path.join(lr, "meta/tasks.parquet"))
        want = sorted(set(ep.filter(pl.col("group") == g["name"])["instruction"].to_list()))
        check(tasks.index.name == "task" and sorted(tasks.index.tolist()) == want, f"lerobot {g['name']}: tasks.parquet restores {len(want)} task strings as the pandas index")
        import datasets

        files = sorted(glob.glob(os.path.join(lr, "data/*/*.parquet")))
        d = datasets.Dataset.from_parquet(files)
        check(len(d) == info["total_frames"], f"lerobot {g['name']}: HF datasets loads {len(d)} frames")
        row = d[len(d) // 2]
        task = tasks.iloc[row["task_index"]].name  # LeRobot's own lookup
        eps = pd.read_parquet(os.path.join(lr, "meta/episodes/chunk-000/file-000.parquet"))
        e = eps[eps.episode_index == row["episode_index"]].iloc[0]
        check(task == e["tasks"][0] and len(row["observation.state"]) == robot + 1, f"lerobot {g['name']}: frame's task is `{task}`")
        check(e["dataset_from_index"] <= row["index"] < e["dataset_to_index"], f"lerobot {g['name']}: episode index ranges hold the frame")
        for key, feat in info["features"].items():
            if feat["dtype"] != "image":
                continue
            img = d.cast_column(key, datasets.Image())[len(d) // 2][key]
            h, w = feat["shape"][:2]
            check(img.size == (w, h), f"lerobot {g['name']}: {key} decodes to {img.size[0]} x {img.size[1]} ({img.mode})")
        stats = json.load(open(os.path.join(lr, "meta/stats.json")))
        check(len(stats["observation.state"]["mean"]) == robot + 1 and stats["action"]["count"] == [info["total_frames"]], f"lerobot {g['name']}: stats.json")
        # stats.json against the frames: min, max, mean, std as computed over them; quantiles
        # (LeRobot's 5,000-bin histograms, where the counts reach q * n) within 0.5 % of each
        # dimension's range of the value where the frames' distribution reaches q.
        import numpy as np

        state = np.array(d.with_format("numpy")["observation.state"], dtype=np.float64)
        s = {k: np.array(v) for k, v in stats["observation.state"].items()}
        span = np.maximum(state.max(0) - state.min(0), 1e-9)
        close = np.allclose(s["min"], state.min(0)) and np.allclose(s["max"], state.max(0)) and np.allclose(s["mean"], state.mean(0)) and np.allclose(s["std"], state.std(0))
        qs = all(np.all(np.abs(s[f"q{q:02d}"] - np.quantile(state, q / 100, axis=0, method="inverted_cdf")) <= 0.005 * span) for q in (1, 10, 50, 90, 99))
        check(close and qs, f"lerobot {g['name']}: stats.json holds the frames' statistics")
        # meta/episodes: LeRobot's per-episode stats/<feature>/<stat> columns for every feature
        # it computes them for, each episode's equal to its own frames'.
        numeric = [k for k, f in info["features"].items() if f["dtype"] not in ("image", "video", "string")]
        names = ["min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"]
        missing = [f"stats/{k}/{n}" for k in numeric for n in names if f"stats/{k}/{n}" not in eps.columns]
        check(not missing, f"lerobot {g['name']}: meta/episodes has stats/* for {len(numeric)} features (missing {missing[:3]})")
        # Images (colour; depth stays in renders/): LeRobot's per-channel statistics in [0, 1],
        # shaped (3, 1, 1), per episode and over the group.
        for key, feat in info["features"].items():
            if feat["dtype"] == "image":
                m = np.array(stats[key]["mean"])
                col = eps[f"stats/{key}/mean"].iloc[0]
                check(m.shape == (3, 1, 1) and np.all((m >= 0) & (m <= 1)) and np.array(col.tolist()).size == 3, f"lerobot {g['name']}: {key} statistics per channel ({m.ravel().round(3).tolist()})")
        # The action is the next frame's state (the last frame holds), gripper included.
        action = np.array(d.with_format("numpy")["action"], dtype=np.float64)
        a, b = (eps.iloc[0]["dataset_from_index"], eps.iloc[0]["dataset_to_index"])
        check(np.array_equal(action[a : b - 1], state[a + 1 : b]) and np.array_equal(action[b - 1], state[b - 1]) and set(np.unique(state[:, -1])) <= {0.0, 1.0}, f"lerobot {g['name']}: action is the next state, the gripper 0 or 1")
        e0 = eps.iloc[len(eps) // 2]
        frames = state[e0["dataset_from_index"] : e0["dataset_to_index"]]
        check(list(e0["stats/observation.state/count"]) == [e0["length"]] and np.allclose(np.array(e0["stats/observation.state/mean"]), frames.mean(0)) and np.allclose(np.array(e0["stats/observation.state/max"]), frames.max(0)), f"lerobot {g['name']}: episode {e0['episode_index']}'s stats are its frames'")

# LeRobot v2.1 (as LeRobot 0.3 reads it): one data file per episode, JSON-lines metadata, and
# GR00T's modality.json slicing the state and action.
if "lerobot_v21" in card["files"]:
    for g in card["groups"]:
        lr = os.path.join("lerobot_v21", g["name"])
        info = json.load(open(os.path.join(lr, "meta/info.json")))
        lines = lambda name: [json.loads(l) for l in open(os.path.join(lr, "meta", name))]
        eps, tasks, ep_stats = lines("episodes.jsonl"), lines("tasks.jsonl"), lines("episodes_stats.jsonl")
        check(info["codebase_version"] == "v2.1" and len(eps) == info["total_episodes"] == len(ep_stats) and len(tasks) == info["total_tasks"], f"lerobot_v21 {g['name']}: info.json, {len(eps)} episodes, {len(tasks)} tasks")
        frames = 0
        for e in eps:
            path = os.path.join(lr, info["data_path"].format(episode_chunk=e["episode_index"] // info["chunks_size"], episode_index=e["episode_index"]))
            t = pq.read_table(path)
            ok = t.num_rows == e["length"] and t.column("episode_index").to_pylist() == [e["episode_index"]] * e["length"] and t.column("frame_index").to_pylist() == list(range(e["length"])) and t.column("index")[0].as_py() == frames
            if not ok:
                break
            frames += e["length"]
        check(ok and frames == info["total_frames"], f"lerobot_v21 {g['name']}: {frames} frames in one file per episode, indices in order")
        m = json.load(open(os.path.join(lr, "meta/modality.json")))
        width = info["features"]["observation.state"]["shape"][0]
        spans = sorted((v["start"], v["end"]) for v in m["state"].values())
        check(spans[0][0] == 0 and spans[-1][1] == width and all(a[1] == b[0] for a, b in zip(spans, spans[1:])) and m["action"] == m["state"], f"lerobot_v21 {g['name']}: modality.json slices the {width} state dimensions")

# MCAP: channels, counts, and every message decodes with its schema.
if "mcap" in card["files"]:
    total = 0
    for entry in card["files"]["mcap"]:
        with open(entry["path"], "rb") as fh:
            r = make_reader(fh)
            summary = r.get_summary()
            topics = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
            cams = {t for t in topics if t.startswith("/camera/")}
            want_cams = "renders" in card["files"]
            check({"/scene", "/tf", "/joint_states"} <= set(topics) and topics["/scene"] == 1 and bool(cams) == want_cams, f"mcap {entry['path']}: channels {topics}")
            check(sum(topics.values()) == entry["rows"], f"mcap {entry['path']}: {entry['rows']} messages as the card says")
            classes = {}
            per_topic = {}
            # 2026-01-01T00:00:00Z, where automoma's log time starts (not 1970).
            epoch_ns = 1_767_225_600 * 10**9
            for schema, channel, msg in r.iter_messages():
                if schema.id not in classes:
                    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                    pool = descriptor_pool.DescriptorPool()
                    for fd in fds.file:
                        pool.Add(fd)
                    ours = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
                    # Foxglove's official class of the same name must read the same bytes.
                    short = schema.name.split(".")[-1]
                    official = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{short}_pb2"), short)
                    classes[schema.id] = (ours, official)
                ours, official = classes[schema.id]
                m = ours.FromString(msg.data)
                o = official.FromString(msg.data)
                o.DiscardUnknownFields()
                assert o.ByteSize() == len(msg.data), f"{schema.name}: fields the official class does not know"
                assert msg.log_time >= epoch_ns, f"log time {msg.log_time} before 2026"
                if hasattr(o, "timestamp") and o.HasField("timestamp"):
                    assert o.timestamp.seconds * 10**9 + o.timestamp.nanos == msg.log_time, "timestamp = log time"
                per_topic[channel.topic] = per_topic.get(channel.topic, 0) + 1
                if channel.topic == "/joint_states":
                    total += 1
                    assert len(m.joints) == len(card["groups"][0]["joints"])
                elif channel.topic.endswith("/image"):
                    assert o.format == "png" and o.data[:4] == b"\x89PNG"
                elif channel.topic.endswith("/depth"):
                    assert schema.name == "foxglove.RawImage" and o.encoding == "16UC1"
                    assert o.step == 2 * o.width and len(o.data) == o.step * o.height and o.width > 0
                elif channel.topic.endswith("/calibration"):
                    k = list(o.K)
                    assert len(k) == 9 and k[0] > 0 and k[4] > 0 and k[8] == 1 and len(o.P) == 12 and o.width > 0
                    assert o.frame_id == channel.topic[len("/"):-len("/calibration")], o.frame_id
                elif channel.topic.endswith("/points"):
                    assert o.point_stride == 16 and len(o.data) % 16 == 0 and [f.name for f in o.fields][:3] == ["x", "y", "z"]
                elif channel.topic == "/scene":
                    assert all(e.models[0].media_type == "model/stl" and len(e.models[0].data) > 84 for e in o.entities)
            for t in [t for t in topics if t.endswith("/image")]:
                cal = t[: -len("/image")] + "/calibration"
                check(per_topic.get(cal) == per_topic.get(t), f"mcap {entry['path']}: {cal} beside every image of {t}")
            ranges = [json.loads(md.metadata["episodes"]) for md in r.iter_metadata() if md.name == "automoma.episodes"]
            check(ranges and all(x["start_ns"] <= x["end_ns"] for x in ranges[0]), f"mcap {entry['path']}: episode time ranges")
    check(total == n_steps, f"mcap: {total} joint states, one per step, all decoded")

print("dataset check passed")
