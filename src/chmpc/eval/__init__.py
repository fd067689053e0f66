"""Evaluation campaigns: every ego controller against every kind of human, in numbers.

The parts the campaign runner builds on:

- :mod:`chmpc.eval.egos`: the ego controllers by name (``ch``, ``oracle``, ``levelk-1..3``,
  ``maximin``, ``level0``): :func:`make_ego`, :func:`parse_egos`;
- :mod:`chmpc.eval.humans`: the humans by name, with parameters (levels ``0``-``3``; the
  Intelligent Driver Model ``idm``, ``idm-aggressive``, ``idm-defensive`` and the
  gap-accepting ``gap``, :mod:`chmpc.eval.idm`; the level switcher ``switch-1to2`` and the
  noisy ``lk2-noisy``, :mod:`chmpc.eval.levelk_humans`; level-2 humans of other hierarchies
  ``lk2-cold``, ``lk2-bold``, ``lk2-comfort``): :func:`make_human`, :func:`parse_humans`;
- :mod:`chmpc.eval.difference`: :func:`difference_study`, how often a human's actions differ
  from every in-model level's on the same seeds;
- the start distributions are the scenarios' own (:mod:`chmpc.scenarios.starts`,
  ``ScenarioDef.starts``);
- :mod:`chmpc.eval.episode`: :func:`run_record`, one seeded episode to an
  :class:`EpisodeRecord` (its metrics, ``to_row`` / ``from_row``), and :class:`ModelCache`;
- :mod:`chmpc.eval.run`: :func:`run_scenario`, one episode of any ego against any human from
  a chosen start, to a :class:`ScenarioRun`; :func:`replay_episode`, a campaign's episode again.

Campaigns return results and write their data files; they draw nothing (the CLI asks
:mod:`chmpc.viz.campaign` for the plots). Imports: core, engine and scenarios; never the
studies, viz, gym or the CLI.
"""

from chmpc.eval.egos import EGO_NAMES, UndefinedEgoError, ego_defined, make_ego, parse_egos
from chmpc.eval.episode import (EpisodeRecord, ModelCache, ROW_COLUMNS, pair_defined, run_record,
                                simulate_record)
from chmpc.eval.humans import HUMAN_NAMES, human_true_level, make_human, parse_humans
from chmpc.eval.run import SAMPLE_START, Replay, ScenarioRun, replay_episode, run_scenario

__all__ = [
    "EGO_NAMES", "EpisodeRecord", "HUMAN_NAMES", "ModelCache", "ROW_COLUMNS", "Replay",
    "SAMPLE_START", "ScenarioRun", "UndefinedEgoError", "ego_defined", "human_true_level", "make_ego",
    "make_human", "pair_defined", "parse_egos", "parse_humans", "replay_episode", "run_record",
    "run_scenario", "simulate_record",
]
