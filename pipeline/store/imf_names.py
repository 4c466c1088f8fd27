"""The ``imf`` group's names of the three facts of :mod:`pipeline.model.forming`, per evaluation
version: the one table of the rename of evaluation version 3 (docs/thresholds.md#forming).

Since version 3 a store names each stored fact after what it means: ``forming`` for the
combination that forms (the fact :func:`pipeline.model.forming.is_forming` computes, a rate in
the plausible band), ``has_forming_probability`` and ``has_admissible_peak`` for the other two.
Version 2 stored the third as ``rate_in_band`` and, beside them, ``forms_planetesimals`` (the
same as ``has_admissible_peak``); version 1 stored ``forms_planetesimals`` only, meaning "some
level has ``I_P > 0``". The writer (:mod:`pipeline.store.results`) takes its names from here and
the reader (:func:`pipeline.store.imf_attrs.stored_forming_facts`) reads every version by them.
"""

from __future__ import annotations

from pipeline.model.forming import FORMING_FACTS

#: The first evaluation version that stores the facts under :data:`STORED_FACTS`' names.
RENAMED_IN = 3

#: fact of :mod:`pipeline.model.forming` -> its stored name, since :data:`RENAMED_IN`
STORED_FACTS: dict[str, str] = {
    "has_forming_probability": "has_forming_probability",
    "has_admissible_peak": "has_admissible_peak",
    "rate_in_band": "forming",
}

#: fact -> its stored name in evaluation version 2 (the fact's own name)
VERSION_2_FACTS: dict[str, str] = {fact: fact for fact in FORMING_FACTS}

#: Stored by versions 1 and 2, not written since :data:`RENAMED_IN`: name -> what it meant.
RETIRED: dict[str, str] = {
    "forms_planetesimals": "version 2: has_admissible_peak; version 1: some level has I_P > 0",
}

#: stored name -> the attribute of :class:`pipeline.model.evaluation.StokesEvaluation` it is
#: written from, where the two differ
EVALUATION_FIELDS: dict[str, str] = {
    stored: fact for fact, stored in STORED_FACTS.items() if stored != fact
}


def stored_fact_names(version: int) -> dict[str, str] | None:
    """fact -> its stored name in an ``imf`` group of evaluation ``version``; None for version 1,
    which stored none of the three (the reader derives them)."""
    if version >= RENAMED_IN:
        return dict(STORED_FACTS)
    if version == 2:
        return dict(VERSION_2_FACTS)
    return None
