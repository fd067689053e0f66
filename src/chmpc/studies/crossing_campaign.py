"""Seeded campaigns with several human cars (the crossing, the stream): egos against mixes of levels.

A campaign (:class:`CrossingCampaignSpec`) is a scenario, a number of humans M, a list of egos
(:mod:`chmpc.studies.crossing_egos`), a list of human mixes, a number of episodes per (ego, mix)
cell and a root seed. Episode i has the seed ``SeedSequence(root).spawn(episodes)[i]``'s first
word (as :func:`chmpc.eval.campaign.episode_seeds`), shared by every cell (common random
numbers); from it ``SeedSequence(seed).spawn(2)`` gives one Generator for the start (drawn from
:class:`~chmpc.scenarios.crossing.CrossingStarts` or :class:`~chmpc.scenarios.stream.StreamStarts`,
then the random mix's levels, in that order)
and the seed of the humans' own draws (:func:`chmpc.studies.crossing.run_mix`). Every cell of
episode i therefore starts from the same state, and every ego meets the same levels in it.

**Human mixes** (:func:`parse_mixes`), a comma-separated list of items:

- single levels, e.g. ``1,2``: together *one* random mix, each car's level drawn uniformly from
  that set, independently per car and per episode (cell name ``1,2``; ``2`` alone: every car
  level 2);
- explicit mixes, levels joined by ``-``, one per car front to back in the file's order, e.g.
  ``1-2`` (car 1 level 1, car 2 level 2): each a cell of its own.

``1,2,1-2,2-2`` is three cells: the random mix, then ``1-2`` and ``2-2``. Levels are those of the
file's K (the order the paper's logic predicts is stated for them). Where a level may stand,
``idm`` may too: that car is the intersection's IDM human against the ego
(:func:`chmpc.scenarios.crossing.idm_action`; it keeps apart from the other humans by the
level-k humans' own rule, :func:`~chmpc.scenarios.crossing.follow_action`): ``1-2-idm`` is car 1
level 1, car 2 level 2, car 3 IDM; ``idm`` alone is every car IDM; ``1,idm`` draws each car
uniformly from {level 1, IDM}. CH keeps its belief over K for an IDM car too (the car is outside
its model set: that is what such a cell measures); the oracle has no level to know there and is
refused with any mix that can hold an IDM car (ConfigError naming ``egos``). Records and
summaries name a mix as given (``1-2-idm``) and a drawn one by its cars (``1,idm: idm-1``).

**Records** (:class:`CrossingRecord`, one per episode): the ego's collision (Omega left with
any human during a step), the human-human violations (counted, never hidden, also when the ego
collides), success (the ego crossed the conflict point, or in the stream merged inside the
section, with no collision of its own; ``ego_cross_step`` that step, ``ego_first`` the order
with each human: first across, or merged ahead), steps,
every decision's time, the decisions where no rule met the chance constraint (for ``maximin``: no
sequence safe against every joint human sequence), and whether the order with every human was the
predicted one (:func:`~chmpc.scenarios.crossing.predicted_ego_first` at the episode's start; no
prediction, None, when a car is IDM). **Summaries** per cell (:class:`CrossingCell`): rates with
Wilson 95% intervals (:mod:`chmpc.core.intervals`), written as markdown and json with the records.
Episodes run serially in this process, sharing one set of models (an exact memo) across
episodes: the campaign backends of :mod:`chmpc.eval.backends` run two-player episodes only, and
this layer may not import eval.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.intervals import LEVEL, Estimate, fmt_estimate, rate_estimate
from chmpc.core.seeds import episode_seeds
from chmpc.core.validation import is_int, parse_names
from chmpc.engine.multi import (
    PairwiseModels,
    decide_pairwise,
    prior_beliefs,
)
from chmpc.scenarios.crossing import (
    IDM,
    ROADS,
    CrossingConfig,
    HumanKind,
    crossing_config,
    describe_roads,
)
from chmpc.scenarios import crossing
from chmpc.scenarios.stream import StreamConfig
from chmpc.studies.crossing import definition_named, definition_of, run_mix
from chmpc.studies.crossing_egos import check_ego, infeasible

#: The files a campaign writes into its directory.
RECORDS_FILE = "episodes.json"
SUMMARY_MD = "summary.md"
SUMMARY_JSON = "summary.json"
#: The records of the batches finished so far, appended as they come (removed when done).
PARTIAL_FILE = "episodes.partial.jsonl"


@dataclass(frozen=True)
class HumanMix:
    """A cell's humans: ``name`` as given, and either the set every car's level (or ``"idm"``)
    is drawn from uniformly (``choices``) or the explicit levels, one per car (``levels``)."""

    name: str
    choices: tuple[HumanKind, ...] = ()
    levels: tuple[HumanKind, ...] = ()

    def __post_init__(self) -> None:
        if bool(self.choices) == bool(self.levels):
            raise ConfigError("humans", f"a mix is either a set of levels or explicit levels, got {self}")

    @property
    def may_hold_idm(self) -> bool:
        """Whether an episode of this mix can have an IDM car."""
        return IDM in self.choices or IDM in self.levels

    def draw(self, rng: np.random.Generator, cars: int) -> tuple[HumanKind, ...]:
        """The cars' levels of one episode (explicit levels draw nothing)."""
        if self.levels:
            return self.levels
        return tuple(self.choices[i] for i in rng.integers(0, len(self.choices), size=cars))


def parse_mixes(text: str, cars: int, allowed: Sequence[int]) -> tuple[HumanMix, ...]:
    """The mixes of ``--humans`` (module docstring) for ``cars`` humans, levels in ``allowed``
    or ``idm``."""
    items = [t.strip() for t in str(text).split(",")]
    if not items or any(not t for t in items):
        raise ConfigError("humans", f"expected a comma-separated list of levels or mixes like 1-2, got {text!r}")

    def level(token: str) -> HumanKind:
        if token == IDM:
            return IDM
        if not token.isdigit() or int(token) not in allowed:
            raise ConfigError("humans", f"a human must be a level of {list(allowed)} or {IDM!r}, got {token!r} "
                                        f"in {text!r}")
        return int(token)

    single = [level(t) for t in items if "-" not in t]
    mixes = []
    if single:
        if len(set(single)) != len(single):
            raise ConfigError("humans", f"repeated level in {text!r}")
        mixes.append(HumanMix(",".join(map(str, single)), choices=tuple(single)))
    for t in (t for t in items if "-" in t):
        levels = tuple(level(p) for p in t.split("-"))
        if len(levels) != cars:
            raise ConfigError("humans", f"the mix {t!r} gives {len(levels)} levels for {cars} cars")
        mixes.append(HumanMix(t, levels=levels))
    names = [m.name for m in mixes]
    if len(set(names)) != len(names):
        raise ConfigError("humans", f"repeated mix in {text!r}")
    return tuple(mixes)


def parse_egos(text: str) -> tuple[str, ...]:
    """Comma-separated crossing egos, each checked (:func:`check_ego`), without repeats."""
    return parse_names(str(text), check_ego, "egos", "ego")


@dataclass(frozen=True)
class CrossingCampaignSpec:
    """What to run: the ``scenario`` with several humans (``crossing`` or ``stream``,
    :data:`chmpc.studies.crossing.MULTI_SCENARIOS`), ``cars`` humans (the file's number by
    default), or at the crossing one per approach of ``roads``
    (:func:`~chmpc.scenarios.crossing.crossing_config`), ``egos``, ``humans`` (the ``--humans``
    text), ``episodes`` per cell, the root ``seed`` and the directory ``out``."""

    egos: tuple[str, ...]
    humans: str
    episodes: int
    cars: int | None = None
    seed: int = 0
    out: Path = Path("crossing-eval")
    roads: tuple[str, ...] | None = None
    scenario: str = crossing.NAME
    #: The packaged file with ``cars`` humans or ``roads`` (:func:`crossing_config`), and the parsed mixes.
    config: CrossingConfig | StreamConfig = field(init=False, repr=False, compare=False)
    mixes: tuple[HumanMix, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "egos", parse_egos(",".join(self.egos)))
        for name, low in (("episodes", 1), ("seed", 0)):
            value = getattr(self, name)
            if not is_int(value) or value < low:
                raise ConfigError(name, f"must be an integer >= {low}, got {value!r}")
        object.__setattr__(self, "out", Path(self.out))
        scenario = definition_named(self.scenario)
        if self.scenario == crossing.NAME:
            config = crossing_config(self.cars, None if self.roads is None else tuple(self.roads))
        elif self.roads is not None:
            raise ConfigError("roads", f"the approaches are the crossing's; the {self.scenario} has none")
        else:
            config = scenario.with_cars(self.cars)
        object.__setattr__(self, "config", config)
        object.__setattr__(self, "mixes", parse_mixes(self.humans, config.n_humans, tuple(config.solver.levels)))
        idm = [m.name for m in self.mixes if m.may_hold_idm]
        if idm and not scenario.allows_idm:
            raise ConfigError("humans", f"the {self.scenario} has no IDM human (mix {idm[0]!r}); give levels only")
        if {"oracle", "oracle-terminal"} & set(self.egos) and idm:
            raise ConfigError("egos", f"the oracle is undefined against a human outside the model set: "
                                      f"--humans mix {idm[0]!r} can hold an {IDM!r} car; drop the oracle or the mix")


@dataclass(frozen=True)
class CrossingRecord:
    """One episode (module docstring). ``ego_first[j-1]`` as in
    :class:`~chmpc.scenarios.crossing.CrossingOutcome`, ``ego_cross_step`` its first step past the
    conflict point (None: never); ``predicted`` the order
    :func:`~chmpc.scenarios.crossing.predicted_ego_first` gives at the start; ``order_held``:
    ``ego_first == predicted`` (both None when a car is IDM: no prediction)."""

    ego: str
    humans: str
    episode: int
    seed: int
    levels: tuple[HumanKind, ...]
    start: tuple[float, ...]
    ego_collision: bool
    human_collisions: int
    success: bool
    ego_cross_step: int | None
    steps: int
    ego_first: tuple[bool | None, ...]
    predicted: tuple[bool, ...] | None
    order_held: bool | None
    rule_applied: int
    infeasible_decisions: int
    decision_times_ms: tuple[float, ...]

    @property
    def key(self) -> tuple[str, str, int]:
        """(ego, mix, episode): the record's place in its campaign."""
        return (self.ego, self.humans, self.episode)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_episode(config: CrossingConfig | StreamConfig, models: PairwiseModels, ego: str, mix: HumanMix, episode: int,
                seed: int, ego_models: dict[tuple[int, ...], PairwiseModels] | None = None) -> CrossingRecord:
    """One episode of the campaign: its start and levels from ``seed`` (module docstring), the
    start drawn from the scenario's distribution (:class:`~chmpc.scenarios.paired.MultiScenarioDef`)."""
    scenario = definition_of(config)
    start_seq, draws_seq = np.random.SeedSequence(seed).spawn(2)
    rng = np.random.default_rng(start_seq)
    x0 = scenario.starts.sample(rng, models.game)
    levels = mix.draw(rng, models.game.n_agents)
    run = run_mix(config, levels, int(draws_seq.generate_state(1)[0]), models, x0=x0, ego=ego,
                  ego_models=ego_models)
    o = run.outcome
    predicted = scenario.predicted(models.game, levels, x0)
    order, done_at = scenario.order(o), scenario.completed(o)
    collision = not o.safe
    n_infeasible = sum(infeasible(d) for d in run.decisions)
    return CrossingRecord(
        ego=ego, humans=mix.name, episode=episode, seed=seed, levels=levels, start=tuple(float(v) for v in x0),
        ego_collision=collision, human_collisions=o.n_human_collisions,
        success=done_at is not None and not collision, ego_cross_step=done_at,
        steps=len(run.actions), ego_first=order,
        predicted=predicted, order_held=None if predicted is None else order == predicted,
        rule_applied=o.rule_applied,
        infeasible_decisions=n_infeasible, decision_times_ms=tuple(1000.0 * t for t in run.decision_times))


def run_records(spec: CrossingCampaignSpec, progress: Callable[[CrossingRecord], None] | None = None
                ) -> tuple[CrossingRecord, ...]:
    """Every episode of every cell, episode by episode (every cell of an episode together),
    on one set of models (an exact memo: the records do not depend on what it holds);
    ``progress`` is called with each record."""
    config = spec.config
    scenario = definition_of(config)
    game, x = scenario.make(config)
    models = PairwiseModels(game, scenario.spec(config))
    # the compiled kernels load in a throwaway decision here, not in the first timed one
    decide_pairwise(PairwiseModels(game, models.spec), x, prior_beliefs(models.spec.priors))
    wider: dict[tuple[int, ...], PairwiseModels] = {}
    out = []
    mixes = spec.mixes
    for i, seed in enumerate(episode_seeds(spec.seed, spec.episodes)):
        for ego in spec.egos:
            for mix in mixes:
                record = run_episode(config, models, ego, mix, i, seed, wider)
                out.append(record)
                if progress is not None:
                    progress(record)
    return tuple(out)


@dataclass(frozen=True)
class CrossingCell:
    """The summary of one (ego, mix) cell: counts and Wilson 95% intervals of the rates;
    human-human violations as the episodes with any (rate) and their total; steps' mean;
    decision times' median and 99th percentile [ms] over every decision. ``order_held`` and its
    rate are over the ``predicted`` episodes with a predicted order (those without an IDM car)."""

    ego: str
    humans: str
    n: int
    ego_collisions: int
    ego_collision_rate: Estimate
    successes: int
    success_rate: Estimate
    predicted: int
    order_held: int
    order_held_rate: Estimate
    human_collision_episodes: int
    human_collision_rate: Estimate
    human_collisions: int
    infeasible_decisions: int
    mean_steps: float
    decisions: int
    decision_ms_median: float
    decision_ms_p99: float

    def __post_init__(self) -> None:
        for name in ("ego_collisions", "successes", "predicted", "human_collision_episodes"):
            if not 0 <= getattr(self, name) <= self.n:
                raise ConfigError("cell", f"{name} = {getattr(self, name)} outside 0..{self.n} "
                                          f"in {self.ego} vs {self.humans}")
        if (self.successes + self.ego_collisions > self.n or self.human_collisions < self.human_collision_episodes
                or not 0 <= self.order_held <= self.predicted):
            raise ConfigError("cell", f"inconsistent counts in {self.ego} vs {self.humans}")


def summarize_cell(ego: str, humans: str, records: Sequence[CrossingRecord]) -> CrossingCell:
    """The cell's summary from its records."""
    times = np.asarray([t for r in records for t in r.decision_times_ms], dtype=np.float64)
    held = [bool(r.order_held) for r in records if r.order_held is not None]
    return CrossingCell(
        ego=ego, humans=humans, n=len(records),
        ego_collisions=sum(r.ego_collision for r in records),
        ego_collision_rate=rate_estimate([r.ego_collision for r in records]),
        successes=sum(r.success for r in records), success_rate=rate_estimate([r.success for r in records]),
        predicted=len(held), order_held=sum(held), order_held_rate=rate_estimate(held),
        human_collision_episodes=sum(r.human_collisions > 0 for r in records),
        human_collision_rate=rate_estimate([r.human_collisions > 0 for r in records]),
        human_collisions=sum(r.human_collisions for r in records),
        infeasible_decisions=sum(r.infeasible_decisions for r in records),
        mean_steps=float(np.mean([r.steps for r in records])) if records else math.nan,
        decisions=int(times.size),
        decision_ms_median=float(np.median(times)) if times.size else math.nan,
        decision_ms_p99=float(np.percentile(times, 99)) if times.size else math.nan)


def summarize(spec: CrossingCampaignSpec, records: Sequence[CrossingRecord]) -> tuple[CrossingCell, ...]:
    """One cell per (ego, mix), egos first, in the spec's order."""
    return tuple(summarize_cell(e, m.name, [r for r in records if (r.ego, r.humans) == (e, m.name)])
                 for e in spec.egos for m in spec.mixes)


def by_levels(spec: CrossingCampaignSpec, records: Sequence[CrossingRecord]) -> tuple[CrossingCell, ...]:
    """The random mixes' cells split by the levels drawn: one cell per (ego, mix, levels) that
    occurred, named ``mix: levels`` (e.g. ``1,2: 2-1``), levels in lexicographic order."""
    out = []
    for e in spec.egos:
        for m in (m for m in spec.mixes if m.choices):
            rs = [r for r in records if (r.ego, r.humans) == (e, m.name)]
            for levels in sorted({r.levels for r in rs}, key=level_key):
                name = f"{m.name}: {'-'.join(map(str, levels))}"
                out.append(summarize_cell(e, name, [r for r in rs if r.levels == levels]))
    return tuple(out)


def level_key(levels: tuple[HumanKind, ...]) -> tuple[str, ...]:
    """The lexicographic order of drawn levels, written as in cell names (``idm`` after the digits)."""
    return tuple(str(k) for k in levels)


@dataclass(frozen=True)
class Agreement:
    """How often ``ego`` crossed in the same order with every human as ``reference`` did on the
    same episode (same start, same levels, same seeds): ``same`` of ``n`` episodes."""

    ego: str
    humans: str
    reference: str
    n: int
    same: int
    rate: Estimate


def agreements(spec: CrossingCampaignSpec, records: Sequence[CrossingRecord], reference: str = "oracle"
               ) -> tuple[Agreement, ...]:
    """Per ego other than ``reference`` and per cell (the mixes, then the random mixes by the
    levels drawn), the episodes whose ``ego_first`` equals the reference's; () without it."""
    if reference not in spec.egos:
        return ()
    ref = {(r.humans, r.episode): r for r in records if r.ego == reference}
    out = []
    for e in (e for e in spec.egos if e != reference):
        rs = [r for r in records if r.ego == e]
        groups = [(m.name, [r for r in rs if r.humans == m.name]) for m in spec.mixes]
        for m in (m for m in spec.mixes if m.choices):
            for levels in sorted({r.levels for r in rs if r.humans == m.name}, key=level_key):
                groups.append((f"{m.name}: {'-'.join(map(str, levels))}",
                               [r for r in rs if r.humans == m.name and r.levels == levels]))
        for name, group in groups:
            flags = [r.ego_first == ref[(r.humans, r.episode)].ego_first for r in group]
            out.append(Agreement(e, name, reference, len(flags), sum(flags), rate_estimate(flags)))
    return tuple(out)


HEADER = ("ego", "humans", "n", "ego collision % [95% CI]", "success % [95% CI]", "predicted order % [95% CI]",
          "episodes with human-human violations % [95% CI]", "human-human violations", "infeasible decisions",
          "steps, mean", "decision ms, median / p99")


def cell_table(cells: Sequence[CrossingCell]) -> list[str]:
    """The markdown rows of ``cells`` under :data:`HEADER`."""
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(HEADER) - 2)) + "|"]
    for c in cells:
        lines.append("| " + " | ".join([
            c.ego, c.humans, str(c.n), fmt_estimate(c.ego_collision_rate, 100), fmt_estimate(c.success_rate, 100),
            fmt_estimate(c.order_held_rate, 100), fmt_estimate(c.human_collision_rate, 100), str(c.human_collisions),
            str(c.infeasible_decisions), f"{c.mean_steps:.1f}",
            f"{c.decision_ms_median:.1f} / {c.decision_ms_p99:.1f}"]) + " |")
    return lines


def summary_markdown(spec: CrossingCampaignSpec, cells: Sequence[CrossingCell],
                     split: Sequence[CrossingCell] = (), agree: Sequence[Agreement] = ()) -> str:
    """The campaign's table with a heading and a legend, then the random mixes split by the
    levels drawn (:func:`by_levels`) and the agreement with the oracle's order
    (:func:`agreements`) when given."""
    m = spec.config.n_humans
    where = describe_roads(spec.config.initial.roads) if spec.scenario == crossing.NAME else ""
    lines = [f"## {spec.scenario}, M = {m} humans{where}: {spec.episodes} episodes per cell, root seed {spec.seed}", "",
             *cell_table(cells)]
    if split:
        lines += ["", "### The random mixes by the levels drawn (car 1 first)", "", *cell_table(split)]
    if agree:
        lines += ["", f"### The same order with every human as the {agree[0].reference} (same episode)", "",
                  "| ego | humans | n | same order % [95% CI] |", "|---|---|---:|---:|"]
        lines += [f"| {a.ego} | {a.humans} | {a.n} | {fmt_estimate(a.rate, 100)} |" for a in agree]
    if spec.scenario == crossing.NAME:
        task = ("success: it crossed with none; predicted order: its order with every human was the one "
                "predicted_ego_first gives at the start (before a level-1 car and every car behind it, after a "
                "level-2 car), over the episodes without an IDM car (— where every episode has one)")
        humans = ("; idm a car driven by the intersection's IDM human (outside the model set)")
    else:
        task = ("success: it merged inside the section with none; predicted order: it merged ahead of or "
                "behind every human as predicted_ahead gives at the start (among the humans alongside it, behind "
                "the level-2 cars at the front up to the first level-1 car, ahead of that car and every car "
                "behind it; the others keep their places), over the episodes without an IDM car")
        humans = "; idm a car driven by the merge's IDM human (outside the model set)"
    lines += ["", f"Rates with Wilson {LEVEL:.0%} intervals. Humans: a set like 1,2 draws each car's level "
                  f"uniformly from it per episode; 1-2 is car 1 level 1, car 2 level 2{humans}. Ego collision: the "
                  f"ego left the safe set with some human during a step; {task}. Every cell starts from the same "
                  "episode seeds (common random numbers).", ""]
    return "\n".join(lines)


def record_from_dict(row: dict[str, Any]) -> CrossingRecord:
    """A record from its :meth:`CrossingRecord.to_dict` (json lists back to tuples)."""
    tuples = ("levels", "start", "ego_first", "predicted", "decision_times_ms")
    return CrossingRecord(**{k: tuple(v) if k in tuples and v is not None else v for k, v in row.items()})


def read_records(path: Path) -> tuple[CrossingRecord, ...]:
    """The records of an ``episodes.json`` (:func:`write_campaign`), as written."""
    return tuple(record_from_dict(row) for row in json.loads(Path(path).read_text())["records"])


def campaign_head(spec: CrossingCampaignSpec) -> dict[str, Any]:
    """What a campaign's files say it is: M, the humans' approaches, the egos, the mixes, the
    episodes, the root seed."""
    head = {"cars": spec.config.n_humans, "egos": list(spec.egos), "humans": spec.humans,
            "episodes": spec.episodes, "seed": spec.seed}
    if spec.scenario == crossing.NAME:  # the crossing's files name no scenario (the first there was)
        return {**head, "roads": list(spec.config.initial.roads)}
    return {"scenario": spec.scenario, **head}


def _same_campaign(head: dict[str, Any], spec: CrossingCampaignSpec, path: Path) -> None:
    """ConfigError naming ``out`` unless ``head`` is ``spec``'s campaign up to its episode count
    (episode i's seed does not depend on the count, so a campaign may be extended)."""
    want = {k: v for k, v in campaign_head(spec).items() if k != "episodes"}
    got = {k: head.get(k) for k in want}
    if "scenario" not in want and "scenario" in head:
        got["scenario"] = head["scenario"]
    if "roads" in want and "roads" not in head and is_int(head.get("cars")):  # written before the approaches: all south
        got["roads"] = [ROADS[0]] * head["cars"]
    if got != want:
        raise ConfigError("out", f"{path} holds another campaign ({got}); this one is {want}: give another --out")


def resume_records(spec: CrossingCampaignSpec) -> dict[tuple[str, str, int], CrossingRecord]:
    """The records already in ``spec.out`` of this campaign's cells and episodes, by (ego,
    mix, episode): from a finished ``episodes.json`` and from the batches an interrupted run
    appended (:data:`PARTIAL_FILE`); ConfigError naming ``out`` when they are another
    campaign's."""
    found: dict[tuple[str, str, int], CrossingRecord] = {}
    done = spec.out / RECORDS_FILE
    if done.is_file():
        data = json.loads(done.read_text())
        _same_campaign(data, spec, done)
        found.update({r.key: r for r in map(record_from_dict, data["records"])})
    partial = spec.out / PARTIAL_FILE
    if partial.is_file():
        lines = [json.loads(line) for line in partial.read_text().splitlines() if line.strip()]
        if lines:
            _same_campaign(lines[0], spec, partial)
        found.update({r.key: r for r in map(record_from_dict, lines[1:])})
    return {k: r for k, r in found.items() if k[2] < spec.episodes}  # the same cells: the heads agree


def append_records(spec: CrossingCampaignSpec, records: Sequence[CrossingRecord]) -> None:
    """Append finished records to ``spec.out``'s :data:`PARTIAL_FILE` (its first line the
    campaign's head), so an interrupted campaign resumes where it stopped."""
    partial = spec.out / PARTIAL_FILE
    lines = [] if partial.is_file() else [json.dumps(campaign_head(spec))]
    with partial.open("a") as f:
        f.write("".join(line + "\n" for line in lines + [json.dumps(r.to_dict()) for r in records]))


def write_campaign(spec: CrossingCampaignSpec, records: Sequence[CrossingRecord]) -> dict[str, Path]:
    """episodes.json, summary.md and summary.json in ``spec.out`` (the partial file of an
    interrupted run removed: everything is in episodes.json now); their paths."""
    spec.out.mkdir(parents=True, exist_ok=True)
    cells, split, agree = summarize(spec, records), by_levels(spec, records), agreements(spec, records)
    files = {"episodes": spec.out / RECORDS_FILE, "summary_md": spec.out / SUMMARY_MD,
             "summary_json": spec.out / SUMMARY_JSON}
    head = campaign_head(spec)
    files["episodes"].write_text(json.dumps({**head, "records": [r.to_dict() for r in records]}) + "\n")
    files["summary_json"].write_text(json.dumps({**head, "interval": f"{LEVEL:.0%} Wilson",
                                                 "cells": [asdict(c) for c in cells],
                                                 "by_levels": [asdict(c) for c in split],
                                                 "agreement": [asdict(a) for a in agree]}, indent=2) + "\n")
    files["summary_md"].write_text(summary_markdown(spec, cells, split, agree))
    (spec.out / PARTIAL_FILE).unlink(missing_ok=True)
    return files
