"""The layers of labcli, written down once, and a test that no import goes up a layer.

From the bottom: the words and numbers every module uses; the physics, the models and
the metrics; what runs a rig (the tick, the controllers, the backends, the run file);
the one run loop; the pipelines around it (the predictions, the robust search, identify,
an experiment); the labs and what is drawn or reported of their runs; the API and the
CLI at the top. A module may import its own layer and those below it, at module level or
inside a function alike; the few that reach up are listed with the reason, each a lazy
delegate or a table the lower layer only reads.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent.parent / "labcli"

LAYERS: list[list[str]] = [
    ["errors", "units", "resources", "interrupts", "formatting", "jit", "__version__"],
    ["params", "sheets", "model", "linear", "signals", "analysis", "step_long", "estimation",
     "design", "responses", "state_feedback"],
    ["tick", "catch_plan", "controllers", "backends", "storage", "outputs", "writer_thread",
     "records", "parallel"],
    ["runner"],
    ["limited", "robust", "identification", "experiment"],
    ["labs", "plotting", "reanalysis", "exchange", "report"],
    ["api", "cli", "__main__", "__init__"],
]  # fmt: skip

#: the imports that go up a layer, each with why it may: "module -> module it imports"
ALLOWED = {
    # the table of labs is read for a lab's pose and sheet (data, not behaviour)
    "labcli/sheets.py -> labcli.labs.registry": "a sheet's path is its lab's",
    "labcli/experiment.py -> labcli.labs.registry": "a lab's pose and its analysis",
    "labcli/identification/records.py -> labcli.labs.registry": "a run's lab's pose",
    "labcli/identification/procedure.py -> labcli.labs.registry": "a held-out run's analysis",
    # lazy delegates: a method that hands its object to the layer that draws it
    "labcli/storage.py -> labcli.labs.registry": "Run.plot: the figure of the run's lab",
    "labcli/storage.py -> labcli.plotting": "Run.plot",
    "labcli/responses.py -> labcli.plotting.bode": "Response.plot",
    "labcli/responses.py -> labcli.plotting.common": "Response.plot",
    # the long-run rule (how long a record is kept whole) is the records module's
    "labcli/design.py -> labcli.records": "a long prediction kept at the records' resolution",
    # the board's bring-up check fits the wiring sign and gain with identify's replay
    "labcli/backends/quanser_check.py -> labcli.identification.fit": "the check's fit",
    "labcli/backends/quanser_check.py -> labcli.identification.records": "the check's fit",
}

LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _top(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _imports(path: Path) -> list[tuple[str, int]]:
    """Every ``labcli`` module ``path`` imports (module level and inside functions)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            if node.module == "labcli":
                out += [(f"labcli.{a.name}", node.lineno) for a in node.names]
            elif node.module.startswith("labcli."):
                out.append((node.module, node.lineno))
        elif isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names if a.name.startswith("labcli.")]
    return out


def test_every_module_has_a_layer():
    missing = set()
    for path in PACKAGE.rglob("*.py"):
        me = path.relative_to(PACKAGE).parts[0].removesuffix(".py")
        if me not in LAYER:
            missing.add(me)
    assert missing == set(), "give each new module its layer in LAYERS"


def test_no_import_goes_up_a_layer():
    upward = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        me = rel.parts[0].removesuffix(".py")
        for module, line in _imports(path):
            if LAYER.get(_top(module), 0) > LAYER[me]:
                edge = f"labcli/{rel} -> {module}"
                if edge not in ALLOWED:
                    upward[edge] = line
    assert upward == {}, "an import goes up a layer (tests/test_layers.py says the layers)"


def test_the_allowed_edges_are_all_still_there():
    """An allowance no import needs any more is taken out of the list."""
    seen = set()
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        seen |= {f"labcli/{rel} -> {module}" for module, _ in _imports(path)}
    assert set(ALLOWED) - seen == set()
