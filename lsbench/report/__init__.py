"""Reports read only the store: leaderboard tables, the web page, figures, publishing.

- :mod:`lsbench.report.leaderboard`: board rows and their table, Markdown, CSV, JSON;
- :mod:`lsbench.report.html`: the self-contained web page of a suite;
- :mod:`lsbench.report.plots`: the figures;
- :mod:`lsbench.report.publish`: writes a suite's folder (byte-identical on republish).
"""

# The output formats of the reporting commands (kept here, import-free, for the CLI).
FORMATS = ("table", "md", "csv", "json")
