"""The Gymnasium door (``pip install 'mjsoft[gym]'``): a random agent and the MFI policy on ``mjsoft/Plane-v0``
with the shaped reward, a few simulated seconds each.

    python examples/gymnasium_env.py [SECONDS]
"""

import sys

try:
    import gymnasium
except ImportError:
    sys.exit("this example needs Gymnasium: pip install 'mjsoft[gym]'")

import mjsoft.gym  # noqa: F401 - registers mjsoft/<Task>-v0
from mjsoft import episode

seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 2.0
env = gymnasium.make("mjsoft/Plane-v0", plant="kinematic", reward="shaped", time_limit=seconds)
print("observation keys:", ", ".join(env.observation_space.spaces), "| action", env.action_space.shape)

agents = {"random": lambda obs: env.action_space.sample(),
          "MFI": episode.make_policy("mfi", env.unwrapped.task)}      # the policy reads the same observation dict
for name, agent in agents.items():
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)
    total, terminated, truncated = 0.0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(agent(obs))
        total += reward
    print(f"{name:6s}: shaped return {total:+.3f} (the fraction of the way covered, less the clearance "
          f"penalties), goal distance {info['goal_distance'] * 1000:.1f} mm")
env.close()
