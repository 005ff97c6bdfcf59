"""The target rules: what they refuse and why, and that their JSON Schema says the same."""

import pytest

from schemas.target import MAX_CLASS_LENGTH, MAX_SLOTS, TargetRules

RULES = TargetRules.of(4, {"R", "G"})


@pytest.mark.parametrize(
    ("target", "problem"),
    [
        (["R", "G", None, "*"], None),
        ([None, None, None, None], None),
        (["R", "G"], "target has 2 slots, the shelf has 4"),
        (["R", "G", "B", None], "target[2] = 'B' is not a known class (known: G, R, null, \"*\")"),
        (["R", "G", "_", None], "target[2] = '_' is not a known class"),
    ],
)
def test_a_target_is_one_known_token_per_slot(target, problem):
    found = RULES.problem(target)
    assert found == problem if problem is None else found is not None and found.startswith(problem)


def test_the_problem_names_the_field_it_was_given():
    assert RULES.problem(["R"], "default_target") == "default_target has 1 slots, the shelf has 4"


def test_the_json_schema_takes_exactly_the_tokens_the_rules_take():
    schema = RULES.json_schema()
    assert (schema["type"], schema["minItems"], schema["maxItems"]) == ("array", 4, 4)
    strings, null = schema["items"]["anyOf"]
    assert null == {"type": "null"} and strings["type"] == "string"
    for token in [*strings["enum"], None]:
        assert RULES.problem([token] * 4) is None
    for token in ["B", "r", "", "_"]:
        assert token not in strings["enum"] and RULES.problem([token] * 4) is not None


@pytest.mark.parametrize(
    ("slots", "classes", "words"),
    [
        (6, {"R", "G"}, None),
        (MAX_SLOTS + 1, {"R"}, f"at most {MAX_SLOTS}"),
        (6, {"R", "*"}, "'*' is not an item class"),
        (6, {"R", "_"}, "'_' is not an item class"),
        (6, {"R", "a b"}, "white space"),
        (6, {"R", "X" * (MAX_CLASS_LENGTH + 1)}, f"({MAX_CLASS_LENGTH} characters)"),
    ],
)
def test_a_cell_whose_classes_a_request_could_not_name_is_refused(slots, classes, words):
    problem = TargetRules.of(slots, classes).cell_problem()
    assert problem is None if words is None else words in (problem or "")
