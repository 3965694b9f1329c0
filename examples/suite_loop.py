"""The dm_control suite loop of README.md: the MFI policy on the ``plane`` task, a few simulated seconds.

    python examples/suite_loop.py [SECONDS]
"""

import sys

import numpy as np

import mjsoft.suite
import mjsoft.tasks
from mjsoft.navigation import MFIPolicy

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 3.0
env = mjsoft.suite.load("sim3", "plane", task_kwargs={"random": 0, "plant": "length", "time_limit": seconds})
task = mjsoft.tasks.load_task("plane")          # or a path to your own task file
policy = MFIPolicy(task.arm, dt=env.control_timestep(), sensing=task.sensing,
                   params=task.controller_overrides("mfi"))
ts = env.reset()
policy.reset()
start = np.linalg.norm(ts.observation["tip_position"] - ts.observation["goal"])
steps, reward = 0, 0.0
while not ts.last():
    ts = env.step(policy(ts))
    steps, reward = steps + 1, reward + ts.reward
    if steps % 100 == 0:
        d = np.linalg.norm(ts.observation["tip_position"] - ts.observation["goal"])
        print(f"t = {env.physics.data.time:5.2f} s   tip to goal {d * 1000:6.1f} mm")
end = np.linalg.norm(ts.observation["tip_position"] - ts.observation["goal"])
print(f"{steps} control steps of {env.control_timestep() * 1000:g} ms: tip to goal {start * 1000:.1f} -> "
      f"{end * 1000:.1f} mm, reward {reward:.1f}, physics {env.physics.status}")
