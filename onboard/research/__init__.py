"""Research tools for the chapter-4 comparison of dimensionality reduction techniques.

Thesis §4.2 and §4.5–4.9: ten techniques with the drtoolbox defaults, the recall error,
the statistics and the report. Some modules need the ``research`` extra (scikit-learn,
matplotlib). The daemon never imports this package: onboard recall uses only the PCA
basis, in numpy.
"""

__all__: list[str] = []
