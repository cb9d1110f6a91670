"""The reference pages in docs/ are generated from the code, and are up to date."""

import re
from pathlib import Path

import pytest

from esail_jax import config as C
from esail_jax._io import docs
from esail_jax._io.variables import DESCRIPTIONS, DIMS, UNITS

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"


@pytest.mark.parametrize("name", sorted(docs.GENERATED))
def test_generated_page_is_up_to_date(name):
    on_disk = (DOCS / name).read_text(encoding="utf-8")
    assert on_disk == docs.GENERATED[name](), f"docs/{name} is stale: run python -m esail_jax._io.docs"


def _rows(text):
    """First cell -> the row's cells, for every Markdown table row."""
    rows = {}
    for line in text.splitlines():
        if line.startswith("| `"):
            cells = [c.strip() for c in re.split(r"(?<!\\)\|", line)[1:-1]]
            rows[cells[0].strip("`")] = cells
    return rows


def test_every_schema_key_is_documented_with_default_units_and_range():
    rows = _rows(docs.config_reference())
    keys = list(C.iter_keys()) + [(f"fault.<i>.{name}", key) for name, key in C.FAULT_KEYS.items()]
    assert len(rows) == len(keys)
    for dotted, key in keys:
        _, default, units, allowed, meaning = rows[dotted]
        assert meaning == key.doc.replace("|", "\\|") and units == key.units, dotted
        if key.range_text():
            assert key.range_text().removeprefix("must be ") in allowed, dotted
        if key.choices:
            assert all(f'"{c}"' in allowed for c in key.choices), dotted
        if key.default is None:
            assert default == "unset" and "or unset" in allowed, dotted
        else:
            assert default.strip("`") not in ("", "unset"), dotted
    page = docs.config_reference()
    assert all(f"## {section}\n\n{C.SECTION_DOCS[section]}" in page for section in C.SCHEMA)


def test_defaults_in_the_page_read_back_as_the_schema_defaults():
    rows = _rows(docs.config_reference())
    for dotted, key in C.iter_keys():
        text = rows[dotted][1].strip("`")
        if key.default is None:
            continue
        if key.kind is float:
            assert float(text) == pytest.approx(key.default, rel=1e-10), dotted  # printed to 10 digits
        elif key.kind is int:
            assert int(text) == key.default, dotted
        elif key.kind is bool:
            assert text == str(key.default).lower(), dotted
        else:
            assert text == f'"{key.default}"', dotted


def test_every_cross_key_rule_is_documented():
    page = docs.config_reference()
    assert len(C.RULES) >= 8
    for rule in C.RULES:
        assert rule.doc in page
        assert all(f"`{k}`" in page for k in rule.keys)


def test_default_toml_in_the_page_loads_as_the_default_config():
    page = docs.config_reference()
    block = page.split("```toml\n", 1)[1].split("```", 1)[0]
    assert C.load_config_text(block) == C.Config()


def test_every_result_variable_is_documented():
    rows = _rows(docs.results_reference())
    for name, dims in DIMS.items():
        cells = rows[name]
        assert cells[1] == "(" + ", ".join(("time",) + tuple(dims)) + ")", name
        assert cells[2] == UNITS[name] and cells[3] == DESCRIPTIONS[name].replace("|", "\\|"), name
    for dim in ("time", "tether", "aux", "axis", "axis_inertial"):
        assert dim in rows
    assert "`thrust` (Fig 10)" in rows["thrust_b"][4]


def test_check_mode_detects_a_stale_page(tmp_path, capsys):
    assert docs.main(["--out", str(tmp_path)]) == 0  # writes both pages
    assert docs.main(["--out", str(tmp_path), "--check"]) == 0
    (tmp_path / "config.md").write_text("stale\n", encoding="utf-8")
    assert docs.main(["--out", str(tmp_path), "--check"]) == 1
    assert "config.md" in capsys.readouterr().err


def test_hand_written_pages_exist_and_readme_links_docs():
    model = (DOCS / "model.md").read_text(encoding="utf-8")
    assert "Departures from the paper" in model and "d = H" in model and "K = 3.09" in model
    citing = (DOCS / "citing.md").read_text(encoding="utf-8")
    assert "10.1016/j.cnsns.2020.105663" in citing and "105663" in citing
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    for page in ("docs/model.md", "docs/config.md", "docs/results.md", "docs/citing.md"):
        assert f"]({page})" in readme, page
    assert "esail plot" in readme
    for target in re.findall(r"\]\(([\w./-]+\.md)(?:#[\w-]+)?\)", (DOCS / "README.md").read_text() + model):
        assert (DOCS / target).exists(), target


def _conclusions():
    """examples/paper_conclusions.py as a module (the script that writes docs/conclusions.md)."""
    import importlib.util
    import sys

    sys.path.insert(0, str(REPO / "examples"))
    spec = importlib.util.spec_from_file_location("paper_conclusions", REPO / "examples" / "paper_conclusions.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_conclusions_page_is_what_the_script_renders_from_its_numbers():
    pc = _conclusions()
    text = (DOCS / "conclusions.md").read_text(encoding="utf-8")
    assert text == pc.render(pc.numbers_in(text)), (
        "docs/conclusions.md is stale: python examples/paper_conclusions.py --render-only")


def test_conclusions_page_numbers_come_from_todays_example_cases():
    """Every case's resolved config (example file + defaults) is the one the page's numbers were run with."""
    pc = _conclusions()
    recorded = pc.numbers_in((DOCS / "conclusions.md").read_text(encoding="utf-8"))["fingerprints"]
    changed = sorted(k for k, v in pc.fingerprints().items() if recorded.get(k) != v)
    assert not changed, (f"the configurations of {changed} changed since docs/conclusions.md was made: "
                         "rerun python examples/paper_conclusions.py")


PACKAGE = REPO / "esail_jax"
PRIVATE = ("_config", "_runtime", "_model", "_solvers", "_drivers", "_io")


def _architecture_table():
    """Every module docs/architecture.md's table names, as a path relative to esail_jax/."""
    named, package = set(), None
    for line in (DOCS / "architecture.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("| ") else []
        if len(cells) < 3 or not cells[1].startswith("`"):
            continue
        package = cells[0].strip("`") or package
        for module in re.findall(r"`([\w/]+\.py)`", cells[1]):
            named.add(f"{package}/{module}")
    return named


def test_architecture_names_every_module_and_only_modules_that_exist():
    """The table of docs/architecture.md and ``ls -R esail_jax`` list the same modules."""
    on_disk = {str(p.relative_to(PACKAGE)) for p in PACKAGE.rglob("*.py")
               if p.name != "__init__.py" and p.relative_to(PACKAGE).parts[0] in PRIVATE}
    named = _architecture_table()
    assert named - on_disk == set(), f"named in architecture.md but missing: {sorted(named - on_disk)}"
    assert on_disk - named == set(), f"modules architecture.md does not name: {sorted(on_disk - named)}"


def test_module_paths_in_the_docs_exist():
    """Every ``_package/module`` a page of docs/ or the README names is a module or package of the tree."""
    missing = []
    for page in [*DOCS.glob("*.md"), REPO / "README.md"]:
        text = page.read_text(encoding="utf-8")
        for package, rest in re.findall(r"(?<![\w.])(" + "|".join(PRIVATE) + r")/([\w/]+)", text):
            path = PACKAGE / package / rest
            stem = path.with_suffix("") if path.suffix == ".py" else path
            if not (stem.with_suffix(".py").exists() or (stem / "__init__.py").exists()):
                missing.append(f"{page.name}: {package}/{rest}")
    assert not missing, missing
