"""Every declared recipe by name (`get`, `python -m tools recipe show NAME`), and which declared
recipe's runs train the weights another is scored from (`training_twin`, `trained_as`)."""

from __future__ import annotations

import dataclasses

from .recipe import PAPER, Recipe, Stage
from .search_live import AHEAD_CANDIDATES, LIVE_3_ENSEMBLES, LIVE_3_FILTERS, LIVE_4_ENSEMBLES, LIVE_5_ENSEMBLES, LIVE_5_TRAIN, LIVE_FILTERS, LIVE_TRAIN, SEARCHES
from .search_offline import STAGE_1, STAGE_2, STAGE_3, STAGE_4, STAGE_5, STAGE_6, STAGE_7, STAGE_8, STAGE_9, STAGE_10, STAGE_11, STAGE_12, STAGE_13, STAGE_14, STAGE_15, STAGE_16, STAGE_17, STAGE_18, STAGE_19, STAGE_20, ZERO_DELAY_1


CANDIDATES = STAGE_1 + STAGE_2 + STAGE_3 + STAGE_4 + STAGE_5 + STAGE_6 + STAGE_7 + STAGE_8 + STAGE_9 + STAGE_10 + STAGE_11 + STAGE_12 + STAGE_13 + STAGE_14 + STAGE_15 + STAGE_16 + STAGE_17 + STAGE_18 + STAGE_19 + STAGE_20 + ZERO_DELAY_1 + LIVE_TRAIN + LIVE_FILTERS + AHEAD_CANDIDATES + LIVE_3_FILTERS + LIVE_3_ENSEMBLES + LIVE_4_ENSEMBLES + LIVE_5_TRAIN + LIVE_5_ENSEMBLES
# Recipes for LOUO rows that no stage compares, declared after stage 18 named its winner: that
# winner's (stage 19's too) training and inference less the ensemble, a single model with
# `min_segment` 5, scored from the single models' fold weights with no training. The variants'
# Table III ordering can then be checked with the chosen merge on one seed's runs per variant,
# a third of what the ensemble of 3 costs.
ROWS = (dataclasses.replace(STAGE_16[0], name=f"{STAGE_16[0].name}_min5", min_segment=5),)
RECIPES = {r.name: r for r in CANDIDATES + ROWS}


def training_twin(recipe: Recipe) -> Recipe:
    """The declared recipe whose weights `recipe` is scored from: for an ensemble, the declared
    single model it averages (same training and `upsample`, no `min_segment` or `prior_adjust`);
    for a single model with `min_segment` or `prior_adjust`, the declared one whose labels it
    merges or whose logits it adjusts (the same); for one that changes only `upsample` of a
    declared recipe that holds labels, that one; else itself."""
    plain = [r for r in CANDIDATES if r.members == 1 and not r.post_processed and r.training() == recipe.training()]
    singles = [r for r in plain if r.upsample == recipe.upsample]
    if recipe.members > 1:
        if not singles:
            raise ValueError(f"recipe {recipe.name}: no declared single model trains as its members do")
        return singles[0]
    if recipe.post_processed and singles:
        return singles[0]
    twins = [r for r in plain if r.upsample == "hold"]
    return twins[0] if recipe.upsample != "hold" and twins else recipe


def trained_as(recipe: Recipe) -> Recipe:
    """The declared recipe whose runs wrote the weights `recipe` is scored from: its training
    twin's, and that one's in turn (a single model with `min_segment` merges the labels of one
    that may itself be scored from another's weights)."""
    while (twin := training_twin(recipe)) is not recipe:
        recipe = twin
    return recipe


def stage_named(number: int, search: str = "offline") -> Stage:
    """Stage `number` of `search`, counted from 1."""
    stages = SEARCHES[search]
    if not 1 <= number <= len(stages):
        raise ValueError(f"no stage {number}: the {search} search has stages 1 to {len(stages)}")
    return stages[number - 1]


def get(name: str) -> Recipe:
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; expected one of {', '.join(RECIPES)}")
    return RECIPES[name]


def show(name: str) -> str:
    """`python -m tools recipe show NAME`: every setting of the recipe, resolved (no chain of
    WINNER definitions to walk), those that differ from the paper's marked, where it was
    declared, and the recipe whose runs train its weights."""
    recipe = RECIPES[name]
    where = [f"{search} search, stage {i}" for search, stages in SEARCHES.items() for i, st in enumerate(stages, 1)
             if any(c.name == name for c in st.candidates) or (st.incumbent and st.incumbent.name == name and search.startswith("live") and recipe.delay_filtered)]
    if not where and any(r.name == name for r in ROWS):
        where = ["a LOUO row no stage compares (ROWS)"]
    if not where and any(r.name == name for r in LIVE_5_TRAIN):
        where = ["live-5-kin search, the training of its candidates"]
    lines = [f"recipe {name}", f"  declared in: {', '.join(where) or 'the paper'}"]
    paper = PAPER.to_dict()
    for k, v in recipe.to_dict().items():
        if k == "name":
            continue
        was = paper.get(k, getattr(PAPER, k))
        lines.append(f"  {k:<19} {v!r}" + (f"   (paper: {was!r})" if v != was else ""))
    twin = trained_as(recipe)
    if twin.name != name:
        lines.append(f"  weights: trained as {twin.name}" + (f", members of seeds s*{recipe.members} to s*{recipe.members}+{recipe.members - 1} for ensemble seed s" if recipe.members > 1 else ""))
    return "\n".join(lines)
