"""The planner's three algorithms by name: the one list the commands and benchmarks use.

* ``uct`` — plain UCT on a tree (thesis §2.2.1): every route to a state is its own node;
* ``tts`` — Transplanted Tree Search (§3.1): one node per state, subtrees transplanted
  to the route with more resources left;
* ``ebtts`` — TTS with EBUCT's experience term R · q(s, m) · e(i, m) (§3.1): the only
  one that is given an experience provider.

EBTTS in two forms (:data:`GUIDANCES`): ``thesis``, EBUCT's term in selection alone (a
memory orders a node's expansions), and ``guided``, ours, with recall-guided expansion
(``SearchConfig.guided_expansion``); a domain adds what else each form means for its
memories (for obstructions: :mod:`onboard.obstruction.session`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from onboard.planning.search import SearchConfig

__all__ = ["ALGORITHMS", "GUIDANCES", "algorithm_config", "check_algorithm", "uses_experience"]

ALGORITHMS: tuple[str, ...] = ("uct", "tts", "ebtts")
GUIDANCES: tuple[str, ...] = ("thesis", "guided")  # the forms of EBTTS (module docstring)


def check_algorithm(algorithm: str) -> str:
    """``algorithm`` if it is one of :data:`ALGORITHMS`, else ValueError naming them."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algorithm!r}: one of {', '.join(ALGORITHMS)}")
    return algorithm


def uses_experience(algorithm: str) -> bool:
    """Whether the algorithm is searched with an experience provider."""
    return check_algorithm(algorithm) == "ebtts"


def algorithm_config(
    algorithm: str, base: SearchConfig | None = None, **options: Any
) -> SearchConfig:
    """The search configuration of ``algorithm``: ``base`` (default
    :class:`SearchConfig`'s defaults) with ``options`` and the algorithm's own switch."""
    config = replace(base or SearchConfig(), **options)
    return replace(config, transpositions=check_algorithm(algorithm) != "uct")
