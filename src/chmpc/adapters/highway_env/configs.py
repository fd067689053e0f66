"""The chmpc scenario tables the adapter runs the CH controller on: the packaged configs with
the values highway-env fixes, each with its reason.

- **Lane width 4 m**, highway-env's ``AbstractLane.DEFAULT_WIDTH``, so lateral positions map
  one to one (chmpc's 3.6 m is the paper's).
- **Speed bounds** of highway-env's traffic: at the intersection its lanes' limit, 10 m/s (the
  ego starts at it, IDM cars drive up to it); on highway-v0 the ego starts at 25 m/s on a
  30 m/s road and the car to overtake drives at 21-24 m/s (highway-env's ``create_random``
  draws 0.7-0.8 of the limit). The ego's speeds are [1, 31]: with +-2 m/s^2 the lattice is then
  the odd speeds, through the ego's 25 m/s start (with [0, 30], the even ones, every ego speed
  was off the lattice by 1 m/s); the human's [0, 26] (above its start, so a level-2 human can
  speed up to resist; below the ego's, the overtaking game's premise).
- **Road extents** that hold a whole highway-env episode: the intersection's access lanes are
  100 m plus 11 m to the centre (``approach = 120``); on the highway x is measured from the
  human's start and an episode covers at most 40 s x 30 m/s (``x_max = 1500``); the merge road
  runs from x = -210 to 250 in chmpc's frame (highway-env's 0-460 m, shifted by 210 m so its
  parallel section 230-310 m is the game's 20 < x <= 100).
- **lane_change_at = 0.5**: highway-env's lane change is gradual (the steering controller),
  and the car's centre crosses the marking 0.37-0.47 s after the command at 6-30 m/s (0.61 s
  at 4 m/s; ``bench/bench_highway.py --lane-change`` measures it); with the packaged 1.0 (the
  paper's jump at the end of the step) the model believes the ego is still in its old lane for
  the whole step: 20 of 50 CH overtakes crashed with it, some cutting back in while still
  beside the other car, none of 200 with 0.5 (``bench_highway.py --lane-change-at 1.0``).
- **The merge section's end, x_end = 95** (highway-env 305 m): ``merge-v0``'s ramp ends in an
  obstacle whose centre is at 310 m. A merge whose lane-change instant (half a period after the
  command, as the model places it) is at x <= 307 m misses it at 4-12 m/s; the latest that
  does is 307 m at 4 m/s and 310 m at 12 m/s (``bench/bench_highway.py --merge-end``), so 305 m
  keeps 2 m in hand.
- **Episode lengths** of highway-env's episodes: 13 s at the intersection (its ``duration``),
  40 s on the highway, 30 s at the merge.
"""

from __future__ import annotations

from typing import Any

#: Per scenario, the tables merged over the packaged TOML (``CHPolicy(name, overrides=...)``).
OVERRIDES: dict[str, dict[str, dict[str, Any]]] = {
    "intersection": {
        "road": {"lane_width": 4.0, "approach": 120.0},
        "ego": {"v_max": 10},
        "human": {"v_max": 10},
        "episode": {"steps": 13},
    },
    "overtaking": {
        "road": {"lane_width": 4.0, "x_min": -500.0, "x_max": 1500.0},
        "ego": {"v_min": 1, "v_max": 31},
        "human": {"v_max": 26},
        "safety": {"lane_change_at": 0.5},
        "episode": {"steps": 40},
    },
    "merging": {
        "road": {"lane_width": 4.0, "x_min": -210.0, "x_max": 250.0},
        "merge": {"x_start": 20.0, "x_end": 95.0},
        "safety": {"lane_change_at": 0.5},
        "episode": {"steps": 30},
    },
}
#: highway-env's x [m] of the game's x = 0 on the merge road: its parallel section starts at
#: 230 m, the game's at x_start = 20.
MERGE_X_OFFSET = 210.0
