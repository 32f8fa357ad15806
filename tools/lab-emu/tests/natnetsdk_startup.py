"""OptiTrack's own Python client (natnetsdk 4.1.1, NatNetClient.py) against lab-emu.

Runs the start-up of natnetsdk's sample (`python -m natnetsdk`, its __main__.py): run(),
connected(), the model definitions, print_configuration(), frames; in unicast optionally a
bitstream switch (the sample's '3'/'4' keys) followed by frames in the new version. Any
exception in one of the client's threads, a frame that does not decode to the expected bodies,
or a version the client did not end up parsing with, fails with a message and exit code 1.

Called by tests/natnetsdk.rs with a JSON description of the expected stream as argv[1].
"""

import io
import json
import socket
import struct
import sys
import threading
import time

from natnetsdk import __main__ as sample
from natnetsdk.NatNetClient import NatNetClient

spec = json.loads(sys.argv[1])
failures = []
lock = threading.Lock()


def fail(msg):
    with lock:
        failures.append(msg)


def on_thread_exception(args):
    fail("exception in thread %s: %s: %s" % (args.thread.name, args.exc_type.__name__, args.exc_value))


threading.excepthook = on_thread_exception

frames = []
bodies = {}
descriptions = []


def on_frame(d):
    with lock:
        frames.append(d)


def on_body(body_id, pos, rot):
    with lock:
        bodies.setdefault(body_id, []).append((pos, rot))


# Two Linux-vs-Windows differences of the client's sockets, worked around here and nowhere
# else (its decoding is untouched):
# - in multicast it binds the data socket to the interface address (127.0.0.1:port), and Linux
#   delivers a group's datagrams only to sockets bound to the group or to INADDR_ANY (Windows
#   delivers to the interface address too). Bind to the group instead, as our hal client does;
# - close() does not wake a recvfrom() blocked in another thread on Linux, so shutdown() would
#   join its unicast data thread (whose socket receives nothing: frames come to the command
#   socket) forever. A datagram to that socket wakes it; see the end.
bind = socket.socket.bind


def bind_data_socket(sock, address):
    if spec["multicast"] and address == ("127.0.0.1", spec["data_port"]):
        address = (spec["group"], spec["data_port"])
    return bind(sock, address)


socket.socket.bind = bind_data_socket

client = NatNetClient()
client.set_client_address("127.0.0.1")
client.set_server_address("127.0.0.1")
client.set_use_multicast(spec["multicast"])
client.command_port = spec["command_port"]
client.data_port = spec["data_port"]
client.multicast_address = spec["group"]
client.new_frame_listener = on_frame
client.rigid_body_listener = on_body

# Keep the model definitions the client decodes (the sample only prints them).
unpack_descriptions = client._NatNetClient__unpack_data_descriptions


def keep_descriptions(*args):
    offset, descs = unpack_descriptions(*args)
    with lock:
        descriptions.append(descs)
    return offset, descs


client._NatNetClient__unpack_data_descriptions = keep_descriptions

# A bitstream switch races with the frames already on their way: the client parses with the
# new version as soon as it has sent "Bitstream,M.m" (NatNetClient.set_nat_net_version), so a
# frame the server encoded before it heard the command, still queued in the client's socket,
# is parsed with the wrong layout and raises in the client's receive thread, which then dies.
# Real Motive races the same way. Such frames, within a second of the switch, are counted and
# reported; any other exception still fails the run.
process_message = client._NatNetClient__process_message
switch_window = {"until": 0.0, "misparsed": 0}


def process_message_at_switch(data, *args, **kwargs):
    try:
        return process_message(data, *args, **kwargs)
    except (struct.error, IndexError, ValueError):
        if time.monotonic() < switch_window["until"]:
            switch_window["misparsed"] += 1
            return None
        raise


client._NatNetClient__process_message = process_message_at_switch

# The client prints every frame; keep that for a failure report, and print only the summary.
log = io.StringIO()
out = sys.stdout
sys.stdout = log


def check_window(version, label):
    """Frames for one second: every body decoded at its expected pose, in `version`."""
    with lock:
        frames.clear()
        bodies.clear()
    time.sleep(1.0)
    with lock:
        n = len(frames)
        seen = {k: list(v) for k, v in bodies.items()}
        counts = sorted({f["rigid_body_count"] for f in frames})
    if n < spec["rate_hz"] * 0.5:
        fail("%s: %d frames in 1 s at %g Hz" % (label, n, spec["rate_hz"]))
    if counts != [len(spec["bodies"])]:
        fail("%s: rigid body counts per frame %s, expected %d" % (label, counts, len(spec["bodies"])))
    for b in spec["bodies"]:
        got = seen.get(b["id"], [])
        if len(got) < n:
            fail("%s: body %d in %d of %d frames" % (label, b["id"], len(got), n))
            continue
        for pos, _rot in got:
            err = max(abs(p - e) for p, e in zip(pos, b["position"]))
            if err > 0.003:
                fail("%s: body %d at %s, expected %s" % (label, b["id"], list(pos), b["position"]))
                break
    server = client.get_nat_net_version_server()
    requested = client.get_nat_net_requested_version()
    if (requested[0], requested[1]) != tuple(version) or (server[0], server[1]) != tuple(version):
        fail("%s: client parses %s, server said %s, expected %s" % (label, requested, server, version))
    print("%s: %d frames, %d bodies, NatNet %s" % (label, n, len(seen), ".".join(map(str, version))), file=out)


if not client.run():
    fail("run() returned False")
time.sleep(1.0)
if not client.connected():
    fail("connected() is False after 1 s")
sample.request_data_descriptions(client)
time.sleep(0.5)
sample.print_configuration(client)
configuration = log.getvalue()
start = configuration.find("Connection Configuration:")
print(configuration[start:configuration.find("  PythonVersion", start)], file=out)

if client.get_application_name() != "Motive":
    fail("application name %r" % client.get_application_name())
if not descriptions:
    fail("no model definitions decoded")
else:
    names = sorted((rb.id_num, rb.sz_name) for rb in descriptions[-1].rigid_body_list)
    want = sorted((b["id"], b["name"]) for b in spec["bodies"])
    names = [(i, n.decode() if isinstance(n, bytes) else n) for i, n in names]
    if names != [tuple(w) for w in want]:
        fail("model definitions %s, expected %s" % (names, want))
expected_switch = (not spec["multicast"]) and spec["version"][0] >= 4
if client.can_change_bitstream_version() != expected_switch:
    fail("can_change_bitstream_version() = %s" % client.can_change_bitstream_version())

check_window(spec["version"], "start-up")
for v in spec.get("switch", []):
    # What the sample's '3' / '4' keys do, then 'c' (print_configuration asks "Bitstream").
    switch_window["until"] = time.monotonic() + 1.0
    code = client.set_nat_net_version(v[0], v[1])
    client.refresh_configuration()
    if code < 0:
        fail("set_nat_net_version(%d, %d) returned %d" % (v[0], v[1], code))
    check_window(v, "after switch to %d.%d" % tuple(v))
    if switch_window["misparsed"]:
        print("switch to %d.%d: %d frame(s) encoded before it, parsed after it (dropped)"
              % (v[0], v[1], switch_window["misparsed"]), file=out)
        switch_window["misparsed"] = 0
client.stop_threads = True
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as wake:
    # NAT_KEEPALIVE: a message the client ignores.
    wake.sendto(b"\x0a\x00\x00\x00", ("127.0.0.1", client.data_socket.getsockname()[1]))
client.shutdown()

sys.stdout = out
if failures:
    for f in failures:
        print("FAIL:", f)
    print("--- client output (tail) ---")
    print(log.getvalue()[-3000:])
    sys.exit(1)
print("natnetsdk: OK")
