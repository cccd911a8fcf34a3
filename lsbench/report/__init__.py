"""Reports read only the store: leaderboard tables, the web page, figures, publishing.

- :mod:`lsbench.report.leaderboard`: board rows: recomputed statistics, rank groups,
  the columns the tasks declare (handed in, never looked up);
- :mod:`lsbench.report.format`: how values, names and states are written;
- :mod:`lsbench.report.tables`: board rows as tables, the one adapter every format uses;
- :mod:`lsbench.render` (below every layer, so that any command can print a table): the
  renderers: terminal, Markdown, CSV, JSON;
- :mod:`lsbench.report.html`: the self-contained web page of a suite, from the same tables;
- :mod:`lsbench.report.plots`: the figures;
- :mod:`lsbench.report.publish`: writes a suite's folder (byte-identical on republish).
"""
