"""What the paper page computes from finished runs: the definition of "forming" and HC20's claims.

- :mod:`pipeline.analysis.claims` — one function per claim C1-C19 of docs/paper.md#claims,
  each returning the project's value and a verdict (C16-C19, the concentration statistics, in
  :mod:`pipeline.analysis.concentration_claims`; the result type, the verdicts and the shared
  helpers in :mod:`pipeline.analysis.claim_helpers`);
- ``cascade paper`` (:mod:`pipeline.figures.paper`) puts the runs, the figures as HC20
  composes them and the claims on one HTML page.

Importing this package draws nothing and reads nothing.
"""

from __future__ import annotations
