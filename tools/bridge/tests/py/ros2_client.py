"""The independent ROS 2 side of spfc-bridge's tests, with no ROS installed: PyPI's
eclipse-zenoh (a router, a raw liveliness subscriber, raw malformed samples) and ROBOTIS's
zenoh-ros2-sdk (subscribers that decode with rosbags' CDR, a publisher, a Trigger client).

    python ros2_client.py router PORT            # serve until stdin closes
    python ros2_client.py tokens PORT OUT        # JSON lines: {"kind": "put"|"delete", "key", "t"}
    python ros2_client.py listen PORT SECONDS IDS OUT   # every topic, decoded, to OUT (JSON)
    python ros2_client.py goal PORT X Y YAW_DEG [FRAME]
    python ros2_client.py bad PORT              # truncated CDR, NaN, wrong frame, no attachment
    python ros2_client.py call PORT SERVICE      # std_srvs/srv/Trigger; prints the response JSON
    python ros2_client.py raw PORT KEY SECONDS   # raw samples: attachment and payload (hex)
    python ros2_client.py hashes                 # rosbags' hash_rihs01 and the SDK's Trigger hash

Every process ends with os._exit (the SDK can hang at exit after an error). The message
definitions come from $ZENOH_ROS2_SDK_CACHE (msgdefs.py fills it from rosbags, offline).
"""
import json
import math
import os
import struct
import sys
import threading
import time

import zenoh

TRIGGER_REQ = "uint8 structure_needs_at_least_one_member"
TRIGGER_RES = "bool success\nstring message"


def say(obj):
    print(json.dumps(obj), flush=True)


def client_config(port):
    c = zenoh.Config()
    c.insert_json5("mode", '"client"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    return c


def router(port):
    c = zenoh.Config()
    c.insert_json5("mode", '"router"')
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    s = zenoh.open(c)
    say({"router": str(s.zid())})
    sys.stdin.read()
    s.close()


def tokens(port, out):
    s = zenoh.open(client_config(port))
    f = open(out, "a", buffering=1)

    def on(sample):
        kind = "put" if sample.kind == zenoh.SampleKind.PUT else "delete"
        f.write(json.dumps({"kind": kind, "key": str(sample.key_expr), "t": time.time()}) + "\n")

    # @ros2_lv is hermetic: `**` alone does not match it.
    sub = s.liveliness().declare_subscriber("@ros2_lv/**", on, history=True)
    say({"watching": True})
    sys.stdin.read()
    sub.undeclare()


def stamp(h):
    return h.stamp.sec + h.stamp.nanosec * 1e-9


def pose_dict(p):
    return {"x": p.position.x, "y": p.position.y, "z": p.position.z,
            "q": [p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]}


def listen(port, seconds, ids, out):
    from zenoh_ros2_sdk import ROS2Subscriber

    got = {}
    lock = threading.Lock()

    def keep(topic, rec):
        rec["recv"] = time.time_ns()
        with lock:
            got.setdefault(topic, []).append(rec)

    def on_pose(topic):
        return lambda m: keep(topic, {"stamp": stamp(m.header), "frame": m.header.frame_id,
                                      **pose_dict(m.pose)})

    def on_odom(topic):
        return lambda m: keep(topic, {"stamp": stamp(m.header), "frame": m.header.frame_id,
                                      "child": m.child_frame_id, **pose_dict(m.pose.pose),
                                      "vx": m.twist.twist.linear.x, "wz": m.twist.twist.angular.z})

    def on_tf(m):
        keep("/tf", {"transforms": [
            {"stamp": stamp(t.header), "parent": t.header.frame_id, "child": t.child_frame_id,
             "x": t.transform.translation.x, "y": t.transform.translation.y,
             "q": [t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                   t.transform.rotation.w]} for t in m.transforms]})

    def on_status(m):
        keep("/formation/status", {"stamp": stamp(m.header), "status": [
            {"level": int(s.level), "name": s.name, "message": s.message,
             "hardware_id": s.hardware_id, "values": {kv.key: kv.value for kv in s.values}}
            for s in m.status]})

    def on_path(m):
        keep("/formation/path", {"stamp": stamp(m.header), "frame": m.header.frame_id,
                                 "poses": [[p.pose.position.x, p.pose.position.y] for p in m.poses]})

    subs = []
    common = dict(router_ip="127.0.0.1", router_port=port)
    for i in ids:
        subs.append(ROS2Subscriber(f"/robot{i}/pose", "geometry_msgs/msg/PoseStamped",
                                   on_pose(f"/robot{i}/pose"), **common))
        subs.append(ROS2Subscriber(f"/robot{i}/odom", "nav_msgs/msg/Odometry",
                                   on_odom(f"/robot{i}/odom"), **common))
    subs.append(ROS2Subscriber("/tf", "tf2_msgs/msg/TFMessage", on_tf, **common))
    subs.append(ROS2Subscriber("/formation/status", "diagnostic_msgs/msg/DiagnosticArray",
                               on_status, **common))
    subs.append(ROS2Subscriber("/formation/path", "nav_msgs/msg/Path", on_path, **common))
    time.sleep(seconds)
    with lock:
        json.dump(got, open(out, "w"))
    say({topic: len(v) for topic, v in got.items()})


def goal_message(pub, x, y, yaw_deg, frame):
    store = pub.session_mgr.store
    T = store.types
    yaw = math.radians(yaw_deg)
    return dict(
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=int(time.time()), nanosec=0),
            frame_id=frame),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0),
            orientation=T["geometry_msgs/msg/Quaternion"](
                x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))))


def goal(port, x, y, yaw_deg, frame="map"):
    from zenoh_ros2_sdk import ROS2Publisher

    pub = ROS2Publisher("/goal_pose", "geometry_msgs/msg/PoseStamped",
                        router_ip="127.0.0.1", router_port=port)
    # Let the router learn of the publisher and match the bridge's subscriber first.
    time.sleep(1.0)
    pub.publish(**goal_message(pub, x, y, yaw_deg, frame))
    time.sleep(0.5)
    say({"published": [x, y, yaw_deg, frame]})


def bad(port):
    """Refused samples: through the SDK (NaN, wrong frame) and hand-made (truncated, no
    attachment, big-endian), each once."""
    from zenoh_ros2_sdk import ROS2Publisher

    pub = ROS2Publisher("/goal_pose", "geometry_msgs/msg/PoseStamped",
                        router_ip="127.0.0.1", router_port=port)
    time.sleep(1.0)
    pub.publish(**goal_message(pub, float("nan"), 1.0, 0.0, "map"))
    pub.publish(**goal_message(pub, 1.0, 1.0, 0.0, "odom"))
    good = bytes(pub.session_mgr.store.serialize_cdr(
        pub.msg_class(**goal_message(pub, 1.0, 1.0, 0.0, "map")), pub.msg_type))
    s = zenoh.open(client_config(port))
    key = pub.keyexpr if hasattr(pub, "keyexpr") else None
    if key is None:
        key = ("0/goal_pose/geometry_msgs::msg::dds_::PoseStamped_/"
               "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8")
    p = s.declare_publisher(key)
    time.sleep(1.0)
    att = struct.pack("<qqB", 1, time.time_ns(), 16) + bytes(16)
    p.put(good[:40], attachment=att)           # truncated
    p.put(b"\x00\x00\x00\x00" + good[4:], attachment=att)  # big-endian header
    p.put(good)                               # no attachment
    time.sleep(0.5)
    say({"sent": ["nan", "frame odom", "truncated", "big-endian", "no attachment"],
         "good_len": len(good)})


def call(port, service):
    from zenoh_ros2_sdk import ROS2ServiceClient

    c = ROS2ServiceClient(service, "std_srvs/srv/Trigger",
                          request_definition=TRIGGER_REQ, response_definition=TRIGGER_RES,
                          router_ip="127.0.0.1", router_port=port, timeout=5.0)
    time.sleep(0.5)
    t0 = time.time()
    r = c.call()
    say({"t_sent": t0, "t_reply": time.time(),
         "success": None if r is None else bool(r.success),
         "message": None if r is None else r.message})


def raw(port, key, seconds):
    s = zenoh.open(client_config(port))
    got = []

    def on(sample):
        att = sample.attachment
        got.append({"key": str(sample.key_expr), "payload": sample.payload.to_bytes().hex(),
                    "attachment": None if att is None else att.to_bytes().hex(),
                    "encoding": str(sample.encoding)})

    sub = s.declare_subscriber(key, on)
    time.sleep(seconds)
    sub.undeclare()
    say(got)


def hashes():
    from rosbags.typesys import Stores, get_typestore
    from zenoh_ros2_sdk.utils import compute_service_type_hash

    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {t: ts.hash_rihs01(t) for t in [
        "geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage",
        "diagnostic_msgs/msg/DiagnosticArray", "nav_msgs/msg/Path"]}
    # rosbags has no std_srvs: the SDK hashes the service from its .srv halves.
    out["std_srvs/srv/Trigger"] = compute_service_type_hash(
        "std_srvs/srv/Trigger", TRIGGER_REQ, TRIGGER_RES)
    say(out)


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    try:
        if cmd == "router":
            router(int(args[0]))
        elif cmd == "tokens":
            tokens(int(args[0]), args[1])
        elif cmd == "listen":
            listen(int(args[0]), float(args[1]), [int(i) for i in args[2].split(",")], args[3])
        elif cmd == "goal":
            goal(int(args[0]), float(args[1]), float(args[2]), float(args[3]), *args[4:5])
        elif cmd == "bad":
            bad(int(args[0]))
        elif cmd == "call":
            call(int(args[0]), args[1])
        elif cmd == "raw":
            raw(int(args[0]), args[1], float(args[2]))
        elif cmd == "hashes":
            hashes()
        else:
            raise SystemExit(f"unknown command {cmd}")
    except Exception as e:  # the SDK may hang at exit after an error
        print(f"ros2_client {cmd}: {type(e).__name__}: {e}", file=sys.stderr, flush=True)
        os._exit(1)
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
