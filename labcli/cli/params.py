"""``labcli params``: the parameter files shipped with labcli, by name."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from labcli.cli.options import force_option


def register(app: typer.Typer) -> None:
    """Add the ``params`` command group to the app."""
    group = typer.Typer(
        help="The shipped parameter files: list, show, copy (then edit for your rig).",
        no_args_is_help=True,
    )
    app.add_typer(group, name="params")

    @group.command("list")
    def list_() -> None:
        """List the shipped parameter files; any --params takes these names.

        Example: labcli step-p --params ideal
        """
        from labcli.resources import shipped_params

        for name, path in shipped_params().items():
            first = path.read_text(encoding="utf-8").splitlines()[0].lstrip("# ").strip()
            typer.echo(f"{name:12s} {first}")

    @group.command("show")
    def show(
        name: Annotated[str, typer.Argument(help="A shipped file's name, e.g. ideal.")],
    ) -> None:
        """Print a shipped parameter file.

        Example: labcli params show ideal
        """
        typer.echo(_path(name).read_text(encoding="utf-8"), nl=False)

    @group.command("copy")
    def copy(
        name: Annotated[str, typer.Argument(help="A shipped file's name, e.g. ip02.")],
        file: Annotated[Path, typer.Argument(metavar="FILE", help="Where to write the copy.")],
        force: force_option("FILE") = False,
    ) -> None:
        """Copy a shipped parameter file, to edit for a rig.

        Example: labcli params copy ip02 my-rig.toml
        """
        from labcli.cli.options import read_by_every_command
        from labcli.outputs import check_distinct, check_output, write_replacing

        check_distinct([("FILE", file)], [("NAME", _path(name)), *read_by_every_command()])
        check_output(file, "FILE", force)
        text = _path(name).read_text(encoding="utf-8")
        write_replacing(file, lambda p: p.write_text(text, encoding="utf-8"), "FILE")
        typer.echo(f"wrote {file}")


def _path(name: str) -> Path:
    from labcli.errors import UsageError
    from labcli.resources import shipped_params

    shipped = shipped_params()
    if name not in shipped:
        raise UsageError(
            f"{name!r} is not a shipped parameter file; use one of {', '.join(shipped)}"
        )
    return shipped[name]
