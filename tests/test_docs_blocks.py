"""Every code block of the docs runs (issue 23): Python blocks and shell commands.

The pages are ``README.md`` and ``docs/*.md``.  A fenced block is run according to the
HTML comment on the line just before its fence (the convention of
``docs/architecture.md``, "Docs that run"):

* no comment: a ``python`` block is executed, the page's blocks in order in one
  namespace (``__name__ == "__main__"``); a ``sh``, ``console``, ``bash`` or unlabelled
  block is run line by line with bash (``$ `` prompts and ``#`` lines dropped), each
  line a ``shiptrack`` command that must exit 0;
* ``<!-- docs-test: quick="CMD" -->``: a long block (the full ``design``, say); ``CMD``,
  its quick form (``shiptrack`` commands joined by ``&&``), runs instead;
* ``<!-- docs-test: covered-by="tests/FILE.py::TEST" -->`` (several joined by commas):
  those tests run the block and check what it prints; here, only that each exists and
  reads the page or runs the block's subcommands;
* ``<!-- docs-test: skip reason="..." -->``: not code to run (a listing, a synopsis, the
  set-up of a fresh clone);
* ``<!-- file: NAME -->``: the block is a file's content, written as ``NAME`` into the
  page's folder before its blocks run.

Blocks of other languages (``toml``, ``text``) and MyST directives (``{toctree}``) are
not run.  Each page runs in its own
temporary folder; ``shiptrack`` is ``python -m shiptrack`` of this interpreter.
"""

from __future__ import annotations

import ast
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
PYTHON = {"python", "py"}
SHELL = {"sh", "console", "bash", "shell", ""}
MARK = re.compile(r"<!--\s*docs-test:\s*(\w[\w-]*)(?:=\"(.*?)\")?(?:\s+(\w+)=\"(.*?)\")?\s*-->")
FILE = re.compile(r"<!--\s*file:\s*(\S+)\s*-->")
FENCE = re.compile(r"^(?:(<!--.*?-->)\n)?```([^`\n]*)\n(.*?)^```\s*$", re.M | re.S)
COMMAND_TIMEOUT_S = 300


@dataclass(frozen=True)
class Block:
    """One fenced block of a page and what the convention says to do with it."""

    page: str
    line: int
    lang: str
    body: str
    action: str          # "python", "shell", "quick", "covered-by", "skip", "file", "none"
    value: str = ""      # the quick command, the covering test, the reason or the file name


def parse(text: str, page: str = "page.md") -> list[Block]:
    """The fenced blocks of ``text`` with their actions; a bad marker raises ValueError."""
    blocks = []
    for m in FENCE.finditer(text):
        comment, info, body = m.group(1), m.group(2).strip(), m.group(3)
        lang = "{directive}" if info.startswith("{") else info.split(" ")[0] if info else ""
        line = text[:m.start()].count("\n") + 1 + (1 if comment else 0)
        where = f"{page}:{line}"
        action, value = ("python" if lang in PYTHON else "shell" if lang in SHELL
                         else "none"), ""
        if comment and (f := FILE.fullmatch(comment)):
            action, value = "file", f.group(1)
        elif comment and comment.lstrip("<!- ").startswith("docs-test"):
            mk = MARK.fullmatch(comment)
            if mk is None:
                raise ValueError(f"{where}: unreadable docs-test marker {comment!r}")
            key, value = mk.group(1), mk.group(2) or ""
            if key == "skip":
                if mk.group(3) != "reason" or not mk.group(4):
                    raise ValueError(f'{where}: skip needs reason="..."')
                value = mk.group(4)
            elif key not in ("quick", "covered-by") or not value:
                raise ValueError(f'{where}: docs-test marker must be quick="CMD", '
                                 f'covered-by="tests/FILE.py::TEST" or skip reason="...", '
                                 f"got {comment!r}")
            if key == "quick" and action != "shell":
                raise ValueError(f"{where}: quick= marks a shell block, not a {lang!r} one")
            action = key
        blocks.append(Block(page, line, lang, body, action, value))
    return blocks


def _lines(body: str) -> list[str]:
    """A shell block's command lines: ``$ `` prompts and ``#`` lines dropped."""
    lines = [ln.strip()[2:] if ln.strip().startswith("$ ") else ln.strip()
             for ln in body.splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def commands(block: Block) -> list[str]:
    """The shell command lines a block runs (its quick form for ``quick``)."""
    if block.action == "quick":
        lines = [c.strip() for c in block.value.split("&&")]
    else:
        lines = _lines(block.body)
    for ln in lines:
        if not ln.startswith("shiptrack ") and ln != "shiptrack":
            raise ValueError(f"{block.page}:{block.line}: {ln!r} is not a shiptrack command; "
                             'mark the block <!-- docs-test: skip reason="..." --> or quick="..."')
    return lines


def _page_blocks(page: Path) -> list[Block]:
    return parse(page.read_text(), str(page.relative_to(ROOT)))


ALL = [b for page in PAGES for b in _page_blocks(page)]
RUN_PAGES = sorted({b.page for b in ALL if b.action in ("python", "shell", "quick")})


# ---------------------------------------------------------------- the convention itself


def test_the_marker_convention_is_parsed_as_documented():
    page = "\n".join([
        "```python", "x = 1", "```",
        '<!-- docs-test: quick="shiptrack bench --quick && shiptrack compile" -->',
        "```sh", "shiptrack bench", "```",
        '<!-- docs-test: covered-by="tests/test_x.py::test_y" -->', "```", "shiptrack run a", "```",
        '<!-- docs-test: skip reason="a listing" -->', "```", "a/", "  b.py", "```",
        "<!-- file: spec.toml -->", "```toml", "base = 1", "```",
        "```console", "$ shiptrack scenarios   # list them", "# a comment", "```",
        "```toml", "x = 2", "```", "```{toctree}", ":maxdepth: 1", "", "quickstart", "```", ""])
    got = [(b.action, b.value, b.line) for b in parse(page)]
    assert got == [("python", "", 1), ("quick", "shiptrack bench --quick && shiptrack compile", 5),
                   ("covered-by", "tests/test_x.py::test_y", 9), ("skip", "a listing", 13),
                   ("file", "spec.toml", 18), ("shell", "", 21), ("none", "", 25), ("none", "", 28)]
    blocks = parse(page)
    assert commands(blocks[1]) == ["shiptrack bench --quick", "shiptrack compile"]
    assert commands(blocks[5]) == ["shiptrack scenarios   # list them"]
    with pytest.raises(ValueError, match="not a shiptrack command"):
        commands(blocks[3])
    for bad in ('<!-- docs-test: quick -->', '<!-- docs-test: skip -->',
                '<!-- docs-test: run="x" -->'):
        with pytest.raises(ValueError, match="docs-test marker|skip needs"):
            parse(bad + "\n```sh\nshiptrack x\n```\n")
    with pytest.raises(ValueError, match="marks a shell block"):
        parse('<!-- docs-test: quick="shiptrack x" -->\n```python\nx\n```\n')


def test_every_block_of_the_docs_is_run_or_marked():
    """Every runnable block is a shiptrack command or Python; every marker is sound."""
    assert len(ALL) > 40 and RUN_PAGES
    for b in ALL:
        if b.action in ("shell", "quick"):
            assert commands(b), f"{b.page}:{b.line}: an empty command block"
        for covering in b.value.split(",") if b.action == "covered-by" else ():
            path, _, name = covering.strip().partition("::")
            test_file = ROOT / path
            assert test_file.is_file() and name, f"{b.page}:{b.line}: {covering} is no test"
            source = test_file.read_text()
            funcs = {n.name: n for n in ast.walk(ast.parse(source))
                     if isinstance(n, ast.FunctionDef)}
            assert name in funcs, f"{b.page}:{b.line}: {covering} does not exist"
            # The covering test reads the page, or (a command block) runs each of its
            # subcommands itself.
            body = ast.get_source_segment(source, funcs[name]) or ""
            reads_page = Path(b.page).name in source
            runs_them = b.action != "python" and b.lang in SHELL and all(
                f'"{shlex.split(line, comments=True)[1]}"' in body for line in _lines(b.body))
            assert reads_page or runs_them, (
                f"{b.page}:{b.line}: {covering} neither reads {Path(b.page).name} nor runs "
                "the block's subcommands")
        if b.action == "file":
            assert "/" not in b.value or b.page.endswith("plugins.md"), b


# ---------------------------------------------------------------- running the pages


def _run_command(line: str, cwd: Path) -> None:
    # bash runs the line as written (redirections, comments); only the program changes.
    full = f"{shlex.quote(sys.executable)} -m shiptrack" + line[len("shiptrack"):]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    done = subprocess.run(["bash", "-c", full], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=COMMAND_TIMEOUT_S, stdin=subprocess.DEVNULL)
    assert done.returncode == 0, (f"`{line}` exited {done.returncode}\n"
                                  f"{done.stdout[-2000:]}\n{done.stderr[-4000:]}")


@pytest.mark.parametrize("page", RUN_PAGES)
def test_the_pages_blocks_run(page, tmp_path, monkeypatch):
    """The page's Python blocks and shell commands, in order, in a fresh folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    blocks = [b for b in ALL if b.page == page]
    for b in blocks:
        if b.action == "file" and "/" not in b.value:
            (tmp_path / b.value).write_text(b.body)
    monkeypatch.chdir(tmp_path)
    namespace: dict = {"__name__": "__main__"}
    ran = 0
    try:
        for b in blocks:
            if b.action == "python":
                exec(compile(b.body, f"{b.page}:{b.line}", "exec"), namespace)  # our docs
                ran += 1
            elif b.action in ("shell", "quick"):
                for line in commands(b):
                    _run_command(line, tmp_path)
                ran += 1
    finally:
        plt.close("all")
    assert ran


def test_the_site_index_lists_every_page():
    """docs/index.md's toctrees hold every page of docs/, the gallery and the API once."""
    text = (ROOT / "docs" / "index.md").read_text()
    entries = [line.strip() for block in re.findall(r"```\{toctree\}\n(.*?)```", text, re.S)
               for line in block.splitlines() if line.strip() and not line.startswith(":")]
    pages = {p.stem for p in (ROOT / "docs").glob("*.md")} - {"index"}
    assert len(entries) == len(set(entries))
    assert set(entries) == pages | {"auto_examples/index", "api/index"}
    gallery = sorted((ROOT / "examples" / "gallery").glob("plot_*.py"))
    assert len(gallery) >= 6
    for example in gallery:  # sphinx-gallery needs a docstring with a title first
        doc = ast.get_docstring(ast.parse(example.read_text()))
        assert doc and set(doc.splitlines()[1]) == {"="}, example.name
