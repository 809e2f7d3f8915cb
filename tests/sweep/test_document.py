"""Inputs documents of sweep cases (offboard.sweep.document): paths, copies, canonical JSON and keys."""

from __future__ import annotations

import pytest

from offboard.sweep.document import PathError, canonical_json, case_key, get_path, set_path, with_values

BASE = {"desired": {"mass": 1.0, "damping_rot": [50.0, 50.0, 50.0]}, "contact": {"ceiling": {"height": -0.2}}}
KNOWN = {"": {"desired", "contact", "duration"}, "desired": {"mass", "damping_rot", "inertia"},
         "contact": {"ceiling"}}


def test_values_are_written_at_their_paths_in_a_copy():
    doc = with_values(BASE, {"desired.mass": 0.5, "desired.damping_rot[2]": 7.0, "contact.ceiling.height": -0.3,
                             "duration": 2.0, "desired.inertia": [1, 1, 1]}, KNOWN)
    assert doc["desired"] == {"mass": 0.5, "damping_rot": [50.0, 50.0, 7.0], "inertia": [1, 1, 1]}
    assert get_path(doc, "contact.ceiling.height") == -0.3 and doc["duration"] == 2.0
    assert BASE["desired"]["mass"] == 1.0 and BASE["desired"]["damping_rot"][2] == 50.0  # the base is untouched


@pytest.mark.parametrize(("path", "words"), [
    ("desired.mas", "not a key of \\[desired\\]; valid: damping_rot, inertia, mass"),
    ("desired.damping_rot[3]", "outside the array"),
    ("desired.mass.x", "not a table"),
    ("durations", "not a key of the top level"),
])
def test_a_bad_path_is_refused_with_what_is_there(path, words):
    with pytest.raises(PathError, match=words):
        set_path(with_values(BASE, {}), path, 1.0, KNOWN)


def test_keys_depend_on_every_input_the_seed_and_the_version_only():
    a = with_values(BASE, {"desired.mass": 0.5})
    b = {"contact": {"ceiling": {"height": -0.2}}, "desired": {"damping_rot": [50.0, 50.0, 50.0], "mass": 0.5}}
    assert canonical_json(a) == canonical_json(b)  # key order does not matter
    k = case_key("scenario:fig6", a, 0, "0.1.0")
    assert k == case_key("scenario:fig6", b, 0, "0.1.0") and len(k) == 16
    assert k != case_key("scenario:fig6", with_values(BASE, {"desired.mass": 0.5000001}), 0, "0.1.0")
    assert k != case_key("scenario:fig6", a, 1, "0.1.0")
    assert k != case_key("scenario:fig6", a, 0, "0.2.0")
    assert k != case_key("scenario:fig7", a, 0, "0.1.0")
