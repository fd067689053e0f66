"""How often a human drives differently from every in-model level, on the same seeds.

A human outside the ego's model set tests the ego's robustness only where it acts unlike the
levels the ego knows. For each episode seed (the campaigns' seeds, :func:`episode_seeds`) the
human's episode is run against an ego, and so is the episode of each reference level k in K
(by default the scenario's K = {1, 2}) with the same ego, the same seed and so the same start
(:func:`chmpc.eval.episode.simulate_record`). The episode *differs* when the human's action
sequence u^2_0..u^2_{T-1} is unlike every reference level's (sequences of different length
differ). The ego draws nothing and decides from the history, so equal human actions mean the
same episode; the level-k humans draw one action per step from the episode's Generator, and
so do the humans built on them (:mod:`chmpc.eval.levelk_humans`), so an episode differs
because the human's behaviour does, not because its draws were shifted.

    >>> study = difference_study("merging", ("gap", "lk2-noisy"), episodes=40)
    >>> print(study.markdown())
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

from chmpc.core.errors import ConfigError
from chmpc.core.validation import is_int
from chmpc.eval.campaign import episode_seeds
from chmpc.eval.egos import EGO_NAMES, ego_defined
from chmpc.eval.episode import ModelCache, simulate_record
from chmpc.eval.humans import canonical_human, human_true_level
from chmpc.eval.summary import Estimate, fmt_estimate, rate_estimate
from chmpc.scenarios import get_definition, load_scenario


@dataclass(frozen=True)
class HumanDifference:
    """One human over the study's episodes: ``differs`` of ``n`` episodes differ from every
    reference level (``fraction``, with its Wilson 95% interval); ``same_as[i]`` episodes are
    the same as reference level ``references[i]``'s (an episode may equal several).

    ``contested``: the episodes where the reference levels do not all drive alike (with one
    reference, none); ``differs_contested`` of them differ from every level
    (``contested_fraction``). Where the levels all drive alike the start leaves no conflict
    (one car clearly ahead, say), and a human built on those levels drives alike too.
    """

    human: str
    n: int
    differs: int
    fraction: Estimate
    references: tuple[int, ...]
    same_as: tuple[int, ...]
    contested: int = 0
    differs_contested: int = 0
    contested_fraction: Estimate = Estimate.undefined()

    def __post_init__(self) -> None:
        if not (0 <= self.differs <= self.n) or len(self.same_as) != len(self.references):
            raise ConfigError("difference", f"inconsistent counts for {self.human}")
        if any(not 0 <= s <= self.n - self.differs for s in self.same_as):
            raise ConfigError("difference", f"inconsistent same-as counts for {self.human}")
        if not (0 <= self.differs_contested <= min(self.contested, self.differs) and self.contested <= self.n):
            raise ConfigError("difference", f"inconsistent contested counts for {self.human}")


@dataclass(frozen=True)
class DifferenceStudy:
    """The study of :func:`difference_study`: one row per human, in the order asked."""

    scenario: str
    ego: str
    episodes: int
    seed: int
    references: tuple[int, ...]
    rows: tuple[HumanDifference, ...]

    def row(self, human: str) -> HumanDifference:
        name = canonical_human(human)
        for r in self.rows:
            if r.human == name:
                return r
        raise KeyError(human)

    def markdown(self) -> str:
        """The study as a markdown table with a heading and a legend."""
        refs = ", ".join(str(k) for k in self.references)
        head = ["human", "episodes", "differs from every level % [95% CI]",
                *(f"same as level {k}" for k in self.references), "levels differ",
                "differs where the levels differ % [95% CI]"]
        lines = [f"## {self.scenario}: human actions against {self.ego}, {self.episodes} episodes, root seed "
                 f"{self.seed}", "", "| " + " | ".join(head) + " |", "|---|" + "---:|" * (len(head) - 1)]
        for r in self.rows:
            lines.append("| " + " | ".join([r.human, str(r.n), fmt_estimate(r.fraction, 100),
                                            *(str(s) for s in r.same_as), str(r.contested),
                                            fmt_estimate(r.contested_fraction, 100)]) + " |")
        lines += ["", f"An episode differs when the human's action sequence is unlike that of every level in "
                      f"{{{refs}}} driving against the same ego from the same seed and start (Wilson 95% "
                      "intervals). *Levels differ*: the episodes where those levels do not all drive alike "
                      "(elsewhere the start leaves no conflict for a level's reasoning to decide).", ""]
        return "\n".join(lines)


Progress = Callable[[str, int], None]


def difference_study(scenario: str, humans: Sequence[str], episodes: int, *, ego: str = "ch", seed: int = 0,
                     references: Sequence[int] | None = None, cache: ModelCache | None = None,
                     progress: Progress | None = None) -> DifferenceStudy:
    """For each human, the episodes (of ``episodes`` seeded as a campaign with root ``seed``)
    whose human actions differ from every reference level's (module docstring).

    ``references``: the in-model levels (default: the scenario's K); ``ego``: the ego every
    episode is driven against; ``progress(human, episode)`` is called after each episode.
    """
    get_definition(scenario)  # ConfigError naming the registered scenarios
    if ego not in EGO_NAMES:
        raise ConfigError("ego", f"unknown ego {ego!r}; expected one of {list(EGO_NAMES)}")
    if not (is_int(episodes) and episodes >= 1):
        raise ConfigError("episodes", f"must be an integer >= 1, got {episodes!r}")
    if not (is_int(seed) and seed >= 0):
        raise ConfigError("seed", f"must be an integer >= 0, got {seed!r}")
    names = tuple(canonical_human(h) for h in humans)
    if not names or len(set(names)) != len(names):
        raise ConfigError("humans", f"expected distinct human names, got {list(humans)}")
    levels = tuple(load_scenario(scenario).spec.levels if references is None else references)
    if not levels or not all(is_int(k) and 0 <= k <= 3 for k in levels):
        raise ConfigError("references", f"must be levels in 0..3 (the campaign's level humans), got {list(levels)}")
    for h in names:
        if not ego_defined(ego, human_true_level(h)):
            raise ConfigError("ego", f"{ego!r} is undefined against human {h!r}")
    cache = ModelCache() if cache is None else cache
    seeds = episode_seeds(seed, episodes)

    def actions(human: str, i: int) -> tuple[int, ...]:
        _, trace = simulate_record(scenario, ego, human, i, seeds[i], cache)
        if progress is not None:
            progress(human, i)
        return tuple(trace.env_actions)

    reference = {k: [actions(str(k), i) for i in range(episodes)] for k in levels}
    contested = [len({reference[k][i] for k in levels}) > 1 for i in range(episodes)]
    rows = []
    for h in names:
        own = [actions(h, i) for i in range(episodes)]
        same = [[own[i] == reference[k][i] for i in range(episodes)] for k in levels]
        differs = [not any(s[i] for s in same) for i in range(episodes)]
        there = [d for d, c in zip(differs, contested) if c]
        rows.append(HumanDifference(h, episodes, sum(differs), rate_estimate(differs), levels,
                                    tuple(sum(s) for s in same), len(there), sum(there), rate_estimate(there)))
    return DifferenceStudy(scenario, ego, episodes, seed, levels, tuple(rows))


__all__ = ["DifferenceStudy", "HumanDifference", "difference_study"]
