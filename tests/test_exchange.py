"""CSV and .mat in and out."""

import numpy as np
import pytest

from labcli.errors import LabcliError, UsageError
from labcli.exchange import export_csv, import_file
from labcli.storage import read_run


def test_import_needs_an_increasing_time_column(tmp_path):
    f = tmp_path / "r.csv"
    f.write_text("t,x\n0,0\n0,0.1\n")
    with pytest.raises(LabcliError, match="must increase"):
        import_file(f, "step-p", None, tmp_path / "r.h5")
    f.write_text("1,2\n3,4\n")
    with pytest.raises(LabcliError, match="no header row"):
        import_file(f, "step-p", None, tmp_path / "r.h5")
    with pytest.raises(UsageError, match="3 names for 2 columns"):
        import_file(f, "step-p", ["t", "x", "ref"], tmp_path / "r.h5")


def test_csv_header_units_are_parsed_and_written(tmp_path):
    t = np.arange(0, 1, 1e-3)
    f = tmp_path / "r.csv"
    np.savetxt(
        f,
        np.column_stack([t, 0.1 * np.tanh(5 * t), 0.1 + 0 * t]),
        delimiter=",",
        header="t [s],x [m],ref [m]",
        comments="",
    )
    path, metrics = import_file(f, "step-p", None, tmp_path / "r.h5")
    run = read_run(path)
    assert run.attrs["backend"] == "import" and metrics["rise_time"] > 0
    out, table = export_csv(run, tmp_path / "again")
    assert table.name == "r-metrics.csv"
    assert out.read_text().startswith("t [s],x [m]")
