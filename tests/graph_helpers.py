"""ROS graph waits for the tests: wait on what the graph shows, never on a sleep."""
from __future__ import annotations

import subprocess
import sys

#: waits until the graph of ROS_DOMAIN_ID lists N publishers of the command topic and M
#: subscribers of the joint states (e.g. the controllers are up and announced), then prints "seen"
GRAPH_WAIT = r'''
import sys, time, rclpy
n, m = int(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node("graph_wait")
deadline = time.monotonic() + 120
while time.monotonic() < deadline:
    if (node.count_publishers("/tether/winch/effort_command") >= n
            and node.count_subscribers("/tether/winch/joint_states") >= m):
        print("seen", flush=True)
        break
    rclpy.spin_once(node, timeout_sec=0.1)
'''


def wait_for_graph(n: int, subscribers: int | None = None) -> None:
    """Block until the graph of this ROS_DOMAIN_ID shows ``n`` publishers of the command topic
    and ``subscribers`` (default ``n``: ``n`` controllers) subscribers of the joint states."""
    m = n if subscribers is None else subscribers
    r = subprocess.run([sys.executable, "-c", GRAPH_WAIT, str(n), str(m)], capture_output=True, text=True,
                       timeout=180)
    assert r.stdout.strip() == "seen", r.stderr


def assert_tf_tree(parent: dict, frames: set, root: str) -> None:
    """``parent`` (child frame -> parent frame, from /tf or a scene's transforms) is one tree over
    exactly ``frames``: every frame reaches ``root`` without a cycle."""
    seen_frames = set(parent) | set(parent.values())
    assert seen_frames == set(frames), seen_frames
    assert seen_frames - set(parent) == {root}
    for f in seen_frames:
        seen = set()
        while f in parent:
            assert f not in seen, f"cycle through {f}"
            seen.add(f)
            f = parent[f]
        assert f == root
