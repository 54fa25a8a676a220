"""Planning: UCT, Transplanted Tree Search (TTS) and experience-based TTS (EBTTS).

Implements thesis §2.2.1 (MCTS with UCT, breadth-first search) and §3.1 (TTS, EBUCT).
One module per concept:

- ``domain``: the problem interface the planner searches over and reward normalisation;
- ``experience``: the recall interface behind EBUCT's q(s, m) and e(i, m);
- ``graph``: nodes, edges, graph invariants and the JSON tree export;
- ``selection``: the UCT / EBUCT rules;
- ``search``: the search loop (UCT on a tree, TTS, EBTTS), budgets and configuration;
- ``algorithms``: the three algorithms by name and their configurations;
- ``bfs``: breadth-first search, the exhaustive baseline and test oracle;
- ``results``: the frozen plan and statistics records;
- ``puzzle``: the 8-puzzle domain, its instance generator and its experience memory.
"""

from onboard.planning.algorithms import ALGORITHMS, GUIDANCES, algorithm_config, uses_experience
from onboard.planning.bfs import breadth_first_search
from onboard.planning.domain import Domain, Transition, normalised_reward
from onboard.planning.experience import ExperienceProvider, Recall
from onboard.planning.results import Plan, SearchOutput, SearchStats, TracePoint
from onboard.planning.search import Budget, Search, SearchConfig, TransplantRecord, search

__all__ = [
    "ALGORITHMS",
    "GUIDANCES",
    "Budget",
    "Domain",
    "ExperienceProvider",
    "Plan",
    "Recall",
    "Search",
    "SearchConfig",
    "SearchOutput",
    "SearchStats",
    "TracePoint",
    "Transition",
    "TransplantRecord",
    "algorithm_config",
    "breadth_first_search",
    "normalised_reward",
    "search",
    "uses_experience",
]
