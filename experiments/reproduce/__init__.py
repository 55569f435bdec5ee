"""The paper's tables, figures and claims from our runs (`python -m experiments.reproduce`).

- `runs`: the run workdirs of a results folder, and the statistics over one method's runs;
- `tables`: the paper's tables and figures as numbers and Markdown, ours beside the paper's;
- `intervals`: differences of means over seeds with a 95 % interval, and a claim's verdict;
- `claims`: the paper's claims, each judged on our numbers;
- `figures`: the figures as PNG files;
- `report`: all of the above written to a folder (``reproduction.md``, ``claims.md``,
  ``results.json``, the figures), and its command line;
- `stages`: the whole reproduction as one resumable command (``... reproduce run``): every
  run trained and evaluated stage by stage, then the report.

Each module imports only modules listed above it; `__main__` picks the command.
"""
