"""`fallin schemas`: the wire's JSON Schemas as files, and the copies committed in docs/schemas/ kept current."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from fallin.agents.wire import SCHEMAS
from fallin.tools.cli import main as cli
from fallin.tools.cli.commands.schemas import SUFFIX, rendered

COMMITTED = Path(__file__).resolve().parent.parent / "docs" / "schemas"


def test_the_committed_schemas_are_what_the_code_generates() -> None:
    committed = {path.name: path.read_text(encoding="utf-8") for path in COMMITTED.glob(f"*{SUFFIX}")}
    assert set(committed) == set(rendered()), "regenerate with: fallin schemas --out docs/schemas --force"
    stale = [name for name, text in rendered().items() if committed[name] != text]
    assert not stale, f"{stale} differ from the code's; regenerate with: fallin schemas --out docs/schemas --force"


def test_schemas_writes_one_file_per_type_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    out = tmp_path / "schemas"
    assert cli.main(["schemas", "--out", str(out)]) == 0
    assert {path.name: json.loads(path.read_text()) for path in out.iterdir()} == {
        f"{name}{SUFFIX}": schema for name, schema in SCHEMAS.items()
    }
    (out / f"obs{SUFFIX}").write_text("mine")
    capsys.readouterr()
    assert cli.main(["schemas", "--out", str(out)]) == 2
    assert capsys.readouterr().err == f"fallin schemas: {out / f'obs{SUFFIX}'} exists (pass --force to overwrite it)\n"
    assert (out / f"obs{SUFFIX}").read_text() == "mine"
    assert cli.main(["schemas", "--out", str(out), "--force"]) == 0
    assert json.loads((out / f"obs{SUFFIX}").read_text()) == SCHEMAS["obs"]


@pytest.mark.parametrize("where", ["missing/deeper", "a-file"])
def test_schemas_into_an_unusable_directory_exits_2_and_makes_nothing(tmp_path: Path, capsys, where: str) -> None:
    (tmp_path / "a-file").write_text("x")
    before = sorted(tmp_path.rglob("*"))
    assert cli.main(["schemas", "--out", str(tmp_path / where)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fallin schemas: ") and err.count("\n") == 1, err
    assert sorted(tmp_path.rglob("*")) == before
