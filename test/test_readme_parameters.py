"""The README's parameter table says what the node declares: every parameter once, at its default."""

import math
import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
#: A row of the README's parameter table: the name in backticks (maybe "(read-only)") and the default cell.
ROW = re.compile(r"^\| `(?P<name>\w+)`(?: \(read-only\))? \| (?P<default>[^|]*?) \|", re.M)


def readme_table() -> dict:
    text = (ROOT / "README.md").read_text()
    section = text[text.index("### Parameters"):]
    section = section[:section.index("\n### ", 1)]
    rows = ROW.findall(section)
    names = [name for name, _ in rows]
    assert len(names) == len(set(names)), f"parameters listed twice: {sorted({n for n in names if names.count(n) > 1})}"
    return dict(rows)


def node_defaults() -> dict:
    """The defaults the node writes with --write-params (config/predictor.yaml, which a test keeps equal to the
    code); a parameter unset by default (written commented out, ``# name: []``) as None."""
    text = (ROOT / "config" / "predictor.yaml").read_text()
    document = yaml.safe_load(text)
    unset = dict.fromkeys(re.findall(r"^    # (\w+): \[\]$", text, re.M))
    return {**unset, **next(iter(document.values()))["ros__parameters"]}


def matches(cell: str, value) -> bool:
    """Whether the README's ``cell`` shows ``value``: a number to the digits it prints, a bool as true/false."""
    cell = cell.strip().strip("`")
    if isinstance(value, bool):
        return cell.split()[0].strip("`") == str(value).lower()
    if isinstance(value, str):
        return cell.strip('"') == value or (value == "" and cell in ('""', "''"))
    number = re.fullmatch(r"(-?\d+)(?:\.(\d+))?(?:e([+-]?\d+))?", cell)
    if number is None:
        return False
    decimals = len(number.group(2) or "")
    exponent = int(number.group(3) or 0)
    return math.isclose(float(cell), float(value), abs_tol=0.5 * 10.0 ** (exponent - decimals) + 1e-12)


def test_the_readme_lists_every_parameter_of_the_node_and_no_other():
    table, defaults = readme_table(), node_defaults()
    assert set(table) - set(defaults) == set(), "README rows for parameters the node does not have"
    assert set(defaults) - set(table) == set(), "parameters the README does not list"


def test_the_readme_shows_each_numeric_and_boolean_default():
    table, defaults = readme_table(), node_defaults()
    wrong = {name: (table[name], value) for name, value in defaults.items()
             if isinstance(value, (bool, int, float)) and not matches(table[name], value)}
    assert not wrong, f"README default (shown, node's): {wrong}"


def test_a_default_that_drifted_is_caught():
    assert matches("0.9264", 0.9264) and matches("100.67", 100.6666) and matches("1e6", 1e6)
    assert not matches("0.95", 0.9264) and not matches("100.7", 100.6) and not matches("1e5", 1e6)
    assert matches("`true` (node, tools; the core: false)", True) and not matches("`false`", True)
