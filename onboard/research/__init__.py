"""Research tools for the chapter-4 comparison of dimensionality reduction techniques.

Thesis §4.2 and §4.5–4.9: ten techniques with the drtoolbox defaults, their scores, the
verdicts on the thesis' findings and the generated report. One module per concept:

- ``techniques``: the ten techniques and their failure detection (§4.2);
- ``metrics``: trustworthiness and the Vargha–Delaney A-test (§4.7–4.8), beside the
  recall error E(t) of §4.6, which lives in :mod:`onboard.recall.metric`;
- ``evaluate``: ``onboard recall evaluate``, views × techniques × datasets;
- ``results``: what a run produced, and its JSON form;
- ``verdicts``: the thesis' findings and Table 4.2 beside ours, with computed verdicts;
- ``markdown``: the text of ``report.md``;
- ``figures``: the figures (Figs 4.4–4.8, Table 4.2), drawn with matplotlib;
- ``report``: the report folder (``report.md``, ``figures/``, ``results.json``).

Some modules need the ``research`` extra (scikit-learn, matplotlib), imported only when
used. The daemon never imports this package: onboard recall uses only the PCA basis and
the recall metric, in numpy.
"""

from onboard.research.evaluate import evaluate_sets, load_sets, run_evaluate
from onboard.research.metrics import a_magnitude, a_table, trustworthiness, vargha_delaney_a
from onboard.research.report import write_report
from onboard.research.results import DatasetResult, EvaluationResults, TechniqueResult, load_results
from onboard.research.techniques import DISPLAY_NAMES, TECHNIQUES, EmbeddingResult, embed
from onboard.research.verdicts import THESIS_SECONDS, Finding, findings

__all__ = [
    "DISPLAY_NAMES",
    "TECHNIQUES",
    "THESIS_SECONDS",
    "DatasetResult",
    "EmbeddingResult",
    "EvaluationResults",
    "Finding",
    "TechniqueResult",
    "a_magnitude",
    "a_table",
    "embed",
    "evaluate_sets",
    "findings",
    "load_results",
    "load_sets",
    "run_evaluate",
    "trustworthiness",
    "vargha_delaney_a",
    "write_report",
]
