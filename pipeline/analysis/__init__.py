"""What the paper page computes from finished runs: the definition of "forming" and HC20's claims.

- :mod:`pipeline.analysis.claims` — one function per claim C1-C29 of docs/paper.md#claims,
  each returning the project's value and a verdict by the claim's rule of
  :mod:`pipeline.analysis.verdict_rules` (C15 in :mod:`pipeline.analysis.mass_loading_claims`,
  C20-C27 in :mod:`pipeline.analysis.statement_claims`, the concentration statistics C16-C19,
  C28, C29 in :mod:`pipeline.analysis.concentration_claims`; the result type, the verdicts and
  the shared helpers in :mod:`pipeline.analysis.claim_helpers`);
- :mod:`pipeline.analysis.reevaluation` and :mod:`pipeline.analysis.choices` — a run evaluated
  again in memory under other model choices, and the claims x choices matrix
  (docs/paper.md#choices);
- ``cascade paper`` (:mod:`pipeline.figures.paper`) puts the runs, the figures as HC20
  composes them and the claims on one HTML page.

Importing this package draws nothing and reads nothing.
"""

from __future__ import annotations
