"""``mfswarm analyze``: the paper's experiments (Engebraaten et al. 2020) as reproducible analyses.

Each module runs one experiment at a :mod:`~repertoires.analysis.budgets` budget and writes PNG
figures, the CSV numbers behind them and a ``summary.json`` into an output directory:
:mod:`uncertainty`, :mod:`transitions`, :mod:`traces`, :mod:`figures_extra` (repertoire figures),
:mod:`noise` (Table 1), :mod:`ablation`.
"""
