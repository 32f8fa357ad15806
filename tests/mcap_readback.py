"""Reads a demo's recordings back with the PyPI `mcap` reader (an implementation independent
of the Rust writer) and checks what a researcher opening them in Foxglove relies on.

argv: OUT_DIR AGENT_IDS(comma-separated) MOCAP_HZ CONTROL_HZ   (a demo's folder)
  or: --sim OUT_DIR AGENT_IDS TRUTH_HZ CONTROL_HZ                 (a `spfc sim` folder: lab.mcap
      with the simulated truth per robot and each agent's control series, virtual clock)

Checks, for OUT/lab.mcap and each OUT/agentN/run.mcap:
- the file is finished: a summary with statistics, chunk indexes, zstd-compressed chunks;
- every channel has a schema; Foxglove ones with their well-known names, JSON Schema encoding;
  every message decodes as JSON;
- per agent: /agentN/pose at the mocap rate, /agentN/telemetry at the control rate (±15 %),
  status, consensus and latency channels, a SceneUpdate channel;
- log times never go backwards within a channel, and the indexed read is in time order;
- in lab.mcap: /truth/K/pose per robot, /lab/scene; every agent pose within 2 cm of the
  ground truth interpolated at the pose's own (mid-exposure) timestamp.
Prints one line of figures per file; exit code 1 with the reasons on any failure.
"""

import bisect
import json
import sys

from mcap.reader import make_reader

sim = sys.argv[1] == "--sim"
args = sys.argv[2:] if sim else sys.argv[1:]
out_dir, ids, mocap_hz, control_hz = args[0], [int(i) for i in args[1].split(",")], float(args[2]), float(args[3])
failures = []


def fail(msg):
    failures.append(msg)


def stamp(ts):
    return ts["sec"] + ts["nsec"] * 1e-9


def read(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("%s: no summary (unfinished file)" % path)
            return None
        if not summary.chunk_indexes:
            fail("%s: no chunk index" % path)
        names = {m.name for m in reader.iter_metadata()}
        want = "spfc.run" if path.endswith("run.mcap") else "spfc.lab"
        if want not in names:
            fail("%s: no %s metadata record (has %s)" % (path, want, names))
        comp = {c.compression for c in summary.chunk_indexes}
        if comp != {"zstd"}:
            fail("%s: chunk compression %s" % (path, comp))
        topics = {}
        last = -1
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if message.log_time < last:
                fail("%s: indexed read out of time order" % path)
            last = message.log_time
            if schema is None:
                fail("%s: %s has no schema" % (path, channel.topic))
                continue
            if schema.encoding != "jsonschema" or channel.message_encoding != "json":
                fail("%s: %s encodings %s/%s" % (path, channel.topic, schema.encoding, channel.message_encoding))
            t = topics.setdefault(channel.topic, {"schema": schema.name, "times": [], "msgs": []})
            t["times"].append(message.log_time)
            t["msgs"].append(json.loads(message.data))
        # File order per channel (what a streaming reader sees).
        f.seek(0)
        seen = {}
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            if message.log_time < seen.get(channel.topic, -1):
                fail("%s: %s goes back in time in file order" % (path, channel.topic))
            seen[channel.topic] = message.log_time
        return summary, topics


def rate(times):
    if len(times) < 2:
        return 0.0
    return (len(times) - 1) / ((times[-1] - times[0]) * 1e-9)


def expect(topics, path, topic, schema):
    t = topics.get(topic)
    if t is None:
        fail("%s: no %s" % (path, topic))
        return None
    if t["schema"] != schema:
        fail("%s: %s has schema %s, expected %s" % (path, topic, t["schema"], schema))
    return t


def check_agent(path, topics, a):
    pose = expect(topics, path, "/agent%d/pose" % a, "foxglove.PoseInFrame")
    tele = expect(topics, path, "/agent%d/telemetry" % a, "spfc.Telemetry")
    expect(topics, path, "/agent%d/mocap" % a, "spfc.MocapBody")
    expect(topics, path, "/agent%d/status" % a, "spfc.Status")
    expect(topics, path, "/agent%d/consensus" % a, "spfc.Consensus")
    expect(topics, path, "/agent%d/latency" % a, "spfc.LatencyInterval")
    expect(topics, path, "/agent%d/scene" % a, "foxglove.SceneUpdate")
    expect(topics, path, "/tf", "foxglove.FrameTransform")
    figures = {}
    for name, t, hz in (("pose", pose, mocap_hz), ("telemetry", tele, control_hz)):
        if t is None:
            continue
        r = rate(t["times"])
        figures[name] = r
        if abs(r - hz) > 0.15 * hz:
            fail("%s: /agent%d/%s at %.1f Hz, expected %.0f" % (path, a, name, r, hz))
    if tele is not None:
        keys = {"e_y", "e_psi", "v", "w", "sdot_ref", "solve_us", "pose_age_ms", "status"}
        missing = keys - set(tele["msgs"][0])
        if missing:
            fail("%s: telemetry lacks %s" % (path, missing))
    lat = topics.get("/agent%d/latency" % a)
    if lat is not None:
        stages = {m["stage"] for m in lat["msgs"]}
        if "e2e" not in stages and not any("e2e" in s for s in stages):
            fail("%s: latency stages %s lack the end-to-end one" % (path, stages))
    return figures


def truth_track(topics, k):
    t = topics.get("/truth/%d/pose" % k)
    if t is None:
        return None
    ts = [stamp(m["timestamp"]) for m in t["msgs"]]
    xy = [(m["pose"]["position"]["x"], m["pose"]["position"]["y"]) for m in t["msgs"]]
    return ts, xy


def truth_at(track, t):
    ts, xy = track
    i = bisect.bisect_left(ts, t)
    if i == 0 or i >= len(ts):
        return None
    a = (t - ts[i - 1]) / (ts[i] - ts[i - 1]) if ts[i] > ts[i - 1] else 0.0
    return (xy[i - 1][0] + a * (xy[i][0] - xy[i - 1][0]), xy[i - 1][1] + a * (xy[i][1] - xy[i - 1][1]))


def check_sim():
    path = "%s/lab.mcap" % out_dir
    r = read(path)
    if r is None:
        return
    summary, topics = r
    expect(topics, path, "/lab/scene", "foxglove.SceneUpdate")
    expect(topics, path, "/tf", "foxglove.FrameTransform")
    for i, a in enumerate(ids):
        for topic, schema, hz in (("/truth/%d/pose" % (i + 1), "foxglove.PoseInFrame", mocap_hz),
                                  ("/agent%d/telemetry" % a, "spfc.SimTelemetry", control_hz)):
            t = expect(topics, path, topic, schema)
            if t is not None and abs(rate(t["times"]) - hz) > 0.15 * hz:
                fail("%s: %s at %.1f Hz, expected %.0f" % (path, topic, rate(t["times"]), hz))
    print("%s: %d messages, %d channels, %d chunks" % (path, summary.statistics.message_count, len(topics), len(summary.chunk_indexes)))


for i, a in enumerate([] if sim else ids):
    path = "%s/agent%d/run.mcap" % (out_dir, a)
    r = read(path)
    if r is None:
        continue
    summary, topics = r
    fig = check_agent(path, topics, a)
    print("%s: %d messages, %d channels, %d chunks, pose %.1f Hz, telemetry %.1f Hz" % (
        path, summary.statistics.message_count, len(topics), len(summary.chunk_indexes),
        fig.get("pose", 0), fig.get("telemetry", 0)))

path = "%s/lab.mcap" % out_dir
r = None if sim else read(path)
if sim:
    check_sim()
if r is not None:
    summary, topics = r
    expect(topics, path, "/lab/scene", "foxglove.SceneUpdate")
    for i, a in enumerate(ids):
        check_agent(path, topics, a)
        k = i + 1
        track = truth_track(topics, k)
        if track is None:
            fail("%s: no /truth/%d/pose" % (path, k))
            continue
        pose = topics.get("/agent%d/pose" % a)
        if pose is None:
            continue
        errs = []
        for m in pose["msgs"]:
            g = truth_at(track, stamp(m["timestamp"]))
            if g is not None:
                p = m["pose"]["position"]
                errs.append(((p["x"] - g[0]) ** 2 + (p["y"] - g[1]) ** 2) ** 0.5)
        if len(errs) < 0.9 * len(pose["msgs"]):
            fail("%s: only %d of %d agent %d poses fall inside the truth track" % (path, len(errs), len(pose["msgs"]), a))
        if errs:
            errs.sort()
            worst, p50 = errs[-1], errs[len(errs) // 2]
            print("%s: agent %d vs truth over %d poses: median %.2f mm, max %.2f mm" % (path, a, len(errs), p50 * 1e3, worst * 1e3))
            if worst > 0.02:
                fail("%s: agent %d pose %.1f mm from the truth" % (path, a, worst * 1e3))
    print("%s: %d messages, %d channels, %d chunks" % (path, summary.statistics.message_count, len(topics), len(summary.chunk_indexes)))

if failures:
    for f in failures[:40]:
        print("FAIL:", f)
    sys.exit(1)
print("mcap: OK")
