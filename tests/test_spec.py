"""The lab spec: every hook declared once, checked when a lab registers, and the doc that
lists them (docs/adding-a-lab.md) in step with it."""

from __future__ import annotations

import re
import types
from pathlib import Path

import pytest

from labcli.errors import ParamsError
from labcli.labs import registry
from labcli.labs.spec import LabSpec, hooks_markdown, sheet_markdown

DOC = Path(__file__).resolve().parent.parent / "docs" / "adding-a-lab.md"


def _module(**names):
    """A lab module holding the required hooks, changed by ``names`` (None removes one)."""
    module = types.ModuleType("toy_spec_lab")
    hooks = {
        "LAB": "toy",
        "procedure": lambda opts: None,
        "SIGNALS": ("t", "x"),
        "HEADLINES": ("final_x",),
        "analyse": lambda run, options: {},
        "rows": lambda design: [],
        "figure": lambda runs: None,
    }
    hooks.update(names)
    for key, value in hooks.items():
        if value is not None:
            if callable(value):
                value.__module__ = module.__name__
            setattr(module, key, value)
    return module


def test_a_complete_module_gives_its_hooks_and_the_defaults():
    spec = LabSpec.from_module(_module(), "toy")
    assert spec.SIGNALS == ("t", "x") and spec.HEADLINES == ("final_x",)
    assert spec.combine is None and spec.OPTIONAL_SIGNALS == () and spec.JUDGED_BY_STEP is False


@pytest.mark.parametrize(
    ("names", "message"),
    [
        ({"analyse": None}, "lab toy (toy_spec_lab): no hook analyse"),
        (
            {"analyse": None, "analyze": lambda run, options: {}},
            "no hook analyse (`analyse(run, options) -> dict`); is analyze a misspelling of it?",
        ),
        (
            {"combin": lambda per_run, run: {}},
            "lab toy (toy_spec_lab): combin is not a lab hook; did you mean combine?",
        ),
        (
            {"HEADLINES": None, "HEADLINE": ("x",)},
            "no hook HEADLINES (the metrics `labcli runs` and `analyze` summarise a run by; "
            "the first one present wins); is HEADLINE a misspelling of it?",
        ),
        (
            {"JUDGED_BY_STEPS": True},
            "JUDGED_BY_STEPS is not a lab hook; did you mean JUDGED_BY_STEP?",
        ),
        ({"figure": "not a function"}, "hook figure must be a function"),
        ({"SIGNALS": "t"}, "hook SIGNALS must be a tuple or list"),
        ({"READS_IN_CHUNKS": "yes"}, "hook READS_IN_CHUNKS must be True or False"),
        ({"LAB": "other"}, "LAB is 'other', the sheet names 'toy'"),
    ],
)
def test_a_missing_misspelt_or_mistyped_hook_is_refused_in_one_line(names, message):
    with pytest.raises(ParamsError) as info:
        LabSpec.from_module(_module(**names), "toy")
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_helper_of_the_module_that_is_no_hook_is_left_alone():
    spec = LabSpec.from_module(_module(bode=lambda run: None, MAX_OMEGA=300.0), "toy")
    assert spec.LAB == "toy"


def test_registering_a_sheet_checks_its_module(tmp_path, monkeypatch):
    (tmp_path / "bad_lab.py").write_text(
        "LAB = 'bad'\nSIGNALS = ('t',)\nHEADLINES = ('x',)\n"
        "def procedure(opts): ...\ndef analyze(run, options): ...\n"
        "def rows(design): ...\ndef figure(runs): ...\n"
    )
    sheet = tmp_path / "bad.toml"
    sheet.write_text('[lab]\nname = "bad"\ntitle = "A bad lab"\nmodule = "bad_lab"\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ParamsError, match="no hook analyse .*; is analyze a misspelling of it"):
        registry.register_sheet(sheet)
    assert registry.find_lab("bad") is None


def test_a_misspelt_sheet_key_is_named(tmp_path):
    sheet = tmp_path / "typo.toml"
    sheet.write_text(
        '[lab]\nname = "typo"\ntitle = "T"\nmodule = "m"\nqiuck = ["--duration", "1s"]\n'
    )
    with pytest.raises(
        ParamsError, match=r"\[lab\] qiuck is not a key of a lab sheet; did you mean quick\?"
    ):
        registry.register_sheet(sheet)
    sheet.write_text('[lab]\nname = "typo"\nmodule = "m"\n')
    with pytest.raises(ParamsError, match=r"\[lab\] has no title"):
        registry.register_sheet(sheet)


def test_every_shipped_lab_meets_the_spec():
    for lab in registry.all_labs():
        spec = lab.spec
        assert spec.LAB == lab.name
        assert set(spec.OPTIONAL_SIGNALS) <= set(spec.SIGNALS), lab.name


def _between(text: str, start: str) -> str:
    at = text.index(start)
    body = text[text.index("\n", at) + 1 :]
    return body[: body.index("<!-- end of")].strip()


def test_the_doc_lists_exactly_the_spec_hooks_and_sheet_keys():
    text = DOC.read_text(encoding="utf-8")
    assert _between(text, "<!-- hooks:") == hooks_markdown()
    assert _between(text, "<!-- sheet keys:") == sheet_markdown()
    listed = re.findall(r"^\| `(\w+)` \|", _between(text, "<!-- hooks:"), re.M)
    assert listed == [name for name, *_ in LabSpec.hooks()]
