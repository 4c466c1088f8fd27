"""What the paper page computes from finished runs: the definition of "forming" and HC20's claims.

- :mod:`pipeline.analysis.forming` — the one definition of a combination that forms
  planetesimals in HC20's sense (docs/paper.md#forming);
- :mod:`pipeline.analysis.claims` — one function per claim C1-C19 of docs/paper.md#claims,
  each returning the project's value and a verdict;
- :mod:`pipeline.analysis.paper` — ``cascade paper``: the runs, the figures as HC20 composes
  them and the claims, on one HTML page.

Importing this package draws nothing and reads nothing.
"""

from __future__ import annotations
