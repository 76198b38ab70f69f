"""What people look at: the HTML scoring report, the evaluation plots and the paper's figures.

- :mod:`pipeline.report.plotting`: headless matplotlib and atomic PNG writes (every figure uses it);
- :mod:`pipeline.report.html`: the self-contained ``report.html`` of ``adhesion score``;
- :mod:`pipeline.report.evaluation_plots`: confusion matrices, S&G thresholds, detection delays;
- :mod:`pipeline.report.paper_figures`, :mod:`pipeline.report.feature_figures`: the paper's Figs. 3, 4, 5, 7.
"""
