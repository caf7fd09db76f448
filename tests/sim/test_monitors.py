"""Tests for covcomm.sim.monitors: the contact pre-check against the full selection."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from covcomm.sim.monitors import ContactClassifier, GeomRole


@given(st.integers(0, 40), st.integers(0, 2**32 - 1))
def test_any_candidate_is_true_whenever_a_contact_is_selected(n_contacts: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    role = rng.choice(list(GeomRole), size=12, p=[0.7, 0.1, 0.1, 0.1])
    clf = ContactClassifier(geom_role=role, geom_owner=np.arange(12))
    pairs = rng.integers(0, 12, (n_contacts, 2))
    candidate = clf.any_candidate(pairs)
    assert type(candidate) is bool
    assert candidate == bool((role[pairs] == GeomRole.CHASSIS).any())
    if clf.select(pairs).size:
        assert candidate
