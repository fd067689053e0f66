"""The CH controller drives highway-env's merging car against highway-env's IDM/MOBIL car.

Needs the highway extra (pip install 'chmpc[highway]'). The environment is merge-v0's road
with the ego on the ramp; the mapping turns highway-env's vehicles into the game's state row,
the policy decides, and its command (acceleration, change lane) goes to the ego's low-level
controller. Run it:

    python examples/highway_env_merge.py
"""

from __future__ import annotations

from chmpc.adapters.highway_env import MAPPINGS, CHDriver, make_env, make_policy


def main(seed: int = 0) -> dict:
    env = make_env("merging", render_mode=None)           # "rgb_array" to draw it with env.render()
    policy = make_policy("merging")                       # CHPolicy on the adapter's tables
    mapping = MAPPINGS["merging"](policy.scenario)        # highway-env's vehicles -> (x1, y1, v1, x2, y2, v2)
    env.reset(seed=seed)
    mapped = mapping.reset(env)
    driver = CHDriver(policy)
    driver.start(mapped)
    game, crashed, merged = policy.scenario.game, False, False
    for _ in range(30):
        _, _, terminated, truncated, info = env.step(driver.act(mapped))  # one 1 s policy period
        mapped = mapping.map(env)
        crashed, merged = info["crashed"], bool(mapped.row[1] > game.highway.lane_width)  # over the marking
        print(f"x {env.vehicle.position[0]:6.1f} m  lane {env.vehicle.lane_index}  v {env.vehicle.speed:4.1f}  "
              f"belief {policy.belief.round(2)}  projection error {policy.last.projection.position_error:.2f} m")
        if crashed or merged or terminated or truncated:
            break
    env.close()
    return {"crashed": bool(crashed), "merged": merged, "x": float(env.vehicle.position[0])}


if __name__ == "__main__":
    print(main())
