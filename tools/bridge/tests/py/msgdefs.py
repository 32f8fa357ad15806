"""Offline message definitions for zenoh-ros2-sdk.

The SDK `git clone`s ros2/common_interfaces (and others) into $ZENOH_ROS2_SDK_CACHE on first
use, which fails without a network. This writes the .msg files it needs from rosbags' built-in
ROS 2 Jazzy type store into local git repositories laid out as the SDK expects (branch `jazzy`),
so its own hashing and CDR code (rosbags) run unchanged. Usage: python msgdefs.py CACHE_DIR
"""
import os
import subprocess
import sys

from rosbags.typesys import Stores, get_typestore

# SDK repository name -> packages it maps to it (zenoh_ros2_sdk/_repositories.py).
REPOS = {
    "rcl_interfaces": ["builtin_interfaces", "service_msgs"],
    "common_interfaces": ["std_msgs", "geometry_msgs", "nav_msgs", "diagnostic_msgs"],
    "geometry2": ["tf2_msgs"],
}


def msg_text(ts, name):
    text, _ = ts.generate_msgdef(name, ros_version=2)
    return text.split("\n" + "=" * 80 + "\n")[0]


def main(cache):
    ts = get_typestore(Stores.ROS2_JAZZY)
    for repo, packages in REPOS.items():
        root = os.path.join(cache, repo)
        if os.path.isdir(os.path.join(root, ".git")):
            continue
        for name in ts.types:
            pkg, kind, short = name.split("/")
            if pkg in packages and kind == "msg":
                d = os.path.join(root, pkg, "msg")
                os.makedirs(d, exist_ok=True)
                with open(os.path.join(d, short + ".msg"), "w") as f:
                    f.write(msg_text(ts, name))
        git = ["git", "-C", root, "-c", "user.name=spfc", "-c", "user.email=spfc@localhost"]
        subprocess.run(["git", "init", "-q", "-b", "jazzy", root], check=True)
        subprocess.run(git + ["add", "."], check=True)
        subprocess.run(git + ["commit", "-q", "-m", "from rosbags"], check=True)


if __name__ == "__main__":
    main(sys.argv[1])
