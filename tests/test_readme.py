"""The README (and every ``docs/*.md``) run as written, so that it cannot drift from the code.

What is collected, per document:

- every fenced ```` ```python ```` block: the blocks of one document run in document order in one
  namespace, as a reader's session would (a later block may use an earlier one's names). The names a
  block uses for the reader's own data are given: ``u``, ``x`` (V, a 3 s closed-loop recording at
  Ts = 1.6e-5 s, from ``simulate(..., record=...)``) and ``chunks`` (that recording as a list of
  (u, x) pieces);
- every line of a fenced block without a language (or ``sh``/``console``/``bash``) and every inline
  code span that is a command: split at ``&&``, each part that starts with ``resotrack`` or
  ``python -m resotrack`` is a command; the other parts (venv, pip, maturin, cargo, gcc: build and
  install steps) are not run here, the tests run against the installed package. The commands of one
  fenced block run in order in one folder (a later line may read what an earlier one wrote); each
  inline command runs alone. An inline span that is only ``resotrack SUBCOMMAND`` is a mention in
  prose (so is ``python -m resotrack`` alone), not a command line.

A line with a placeholder (``[...]``, ``...``, ``a|b``, or an upper-case name such as ``FILE``,
``DIR``, ``NAME``, ``SPEC.toml``, ``HOST``) is a synopsis: not run, but its subcommand must exist
and every ``--option`` it names must be one of that subcommand's (``resotrack.cli._parser``).

How a command is shortened (and nothing else is changed):

- ``simulate``, ``run``, ``evaluate``: ``--duration`` at most 35 s (added when absent; 35 s: the
  frequency error counts from 30 s, so every metric has a value);
- ``evaluate``: ``--profiles`` and ``--floors`` keep their first entry (``--floors 0`` when absent),
  ``--seeds 1``;
- ``design``: its nominal check runs ``--duration`` at most ``MAX_DESIGN_DURATION`` s (the synthesis
  and the stability checks run as written).

Commands run in-process (``resotrack.cli.main``) in a temporary folder in which ``benches`` is the
repository's and ``chamber.wav`` (the README's example of one's own file) is the recording above as a
16-bit WAV with 2.5 V full scale; the python blocks' folder also holds ``out/evaluate`` from
``resotrack evaluate --profiles full-cycle --floors 0 --seeds 1 --trackers pll --duration 35``.
Each command must exit 0. ``SKIP`` lists, with the reason, the only command lines not run.
"""

from __future__ import annotations

import re
import shlex
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from resotrack import cli

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

SKIP = {
    "resotrack sweep benches/population.toml --out out/population":
        "the study itself: 64 runs of 860 s (about 6 min on two workers); its spec is loaded by test_spec_loads",
    "resotrack sweep benches/population-pll.toml --out out/population-pll":
        "the study itself: 64 runs of 860 s; its spec is loaded by test_spec_loads",
}

MAX_DURATION = 35.0
MAX_DESIGN_DURATION = 5.0  # s: the nominal check of resotrack design (past its 4 s ramp)
SHELL_LANGUAGES = ("", "sh", "bash", "console", "shell")
PLACEHOLDER = re.compile(r"\[|\.\.\.|\||(?<![\w.-])[A-Z][A-Z0-9_]*(?:\.[a-z]+)?\b|://[A-Z]")


@dataclass
class Item:
    doc: Path
    line: int
    kind: str  # "python" (a document's python blocks), "commands" (a block's or a span's), "synopsis"
    texts: list = field(default_factory=list)

    @property
    def id(self):
        return f"{self.doc.name}:{self.line}:{self.kind}"


def _commands(text: str):
    """The resotrack commands of one shell line (its comment dropped), split at &&."""
    text = re.sub(r"(^|\s)#.*$", "", text).strip()
    return [part.strip() for part in text.split("&&")
            if re.match(r"(resotrack|python3? -m resotrack)(\s|$)", part.strip())]


def collect(doc: Path):
    """The items of one document (see the module's docstring)."""
    lines = doc.read_text().splitlines()
    items, python, inside, i = [], None, set(), 0
    while i < len(lines):
        m = re.match(r"^(\s*)```(\w*)\s*$", lines[i])
        if not m:
            i += 1
            continue
        indent, lang, start = len(m.group(1)), m.group(2), i
        i += 1
        body = []
        while not re.match(r"^\s*```\s*$", lines[i]):
            body.append((i + 1, lines[i][indent:]))
            i += 1
        inside.update(range(start, i + 1))
        i += 1
        if lang == "python":
            if python is None:
                python = Item(doc, start + 1, "python")
                items.append(python)
            python.texts.append("\n".join(text for _, text in body))
        elif lang in SHELL_LANGUAGES:
            block = Item(doc, start + 1, "commands")
            for n, text in body:
                if text[:1].isspace() or text.lstrip().startswith("["):  # a synopsis's continuation
                    if items and items[-1].kind == "synopsis" and items[-1].doc == doc:
                        items[-1].texts[0] += " " + re.sub(r"(^|\s)#.*$", "", text).strip()
                    continue
                for command in _commands(text):
                    if PLACEHOLDER.search(command):
                        items.append(Item(doc, n, "synopsis", [command]))
                    else:
                        block.texts.append(command)
            if block.texts:
                items.append(block)
    prose = "\n".join("" if n in inside else text for n, text in enumerate(lines))
    for m in re.finditer(r"`([^`\n]+(?:\n[^`\n]+)?)`", prose):
        text = " ".join(m.group(1).split())
        line = prose.count("\n", 0, m.start()) + 1
        for command in _commands(text):
            args = _program_args(command.split())
            if not args or (len(args) == 1 and not args[0].startswith("-")):
                continue  # a mention of the command or of a subcommand
            kind = "synopsis" if PLACEHOLDER.search(command) else "commands"
            items.append(Item(doc, line, kind, [command]))
    return items


def _program_args(words):
    """The words after ``resotrack`` or ``python -m resotrack``."""
    return words[3:] if words[0].startswith("python") else words[1:]


ITEMS = [item for doc in DOCUMENTS for item in collect(doc)]


def argv_of(command: str):
    """The resotrack arguments of a command line, shortened (see the module's docstring)."""
    words = _program_args(shlex.split(command))
    if not words or words[0] not in ("simulate", "run", "evaluate", "design"):
        return words

    def value(flag):
        return words[words.index(flag) + 1] if flag in words else None

    def put(flag, v):
        if flag in words:
            words[words.index(flag) + 1] = v
        else:
            words.extend([flag, v])

    given = value("--duration")
    most = MAX_DESIGN_DURATION if words[0] == "design" else MAX_DURATION
    put("--duration", f"{min(float(given), most) if given else most:g}")
    if words[0] == "evaluate":
        put("--profiles", (value("--profiles") or "full-cycle").split(",")[0])
        put("--floors", (value("--floors") or "0").split(",")[0])
        put("--seeds", "1")
    return words


def main(argv):
    """Exit status of ``resotrack ARGV`` run in-process (the warning printer restored after)."""
    shown = warnings.showwarning
    try:
        return cli.main(argv)
    except SystemExit as e:  # --help, --version, argparse's refusals
        return e.code
    finally:
        warnings.showwarning = shown


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    from resotrack.scenarios import make_config
    from resotrack.simulation import simulate

    path = tmp_path_factory.mktemp("readme-rec") / "rec.npz"
    simulate(make_config("nominal", None, 3.0), progress=False, record=path)
    with np.load(path) as z:
        return np.asarray(z["u"]), np.asarray(z["x"])


@pytest.fixture
def folder(tmp_path, monkeypatch, recording):
    """A working folder as the README's reader has it: ``benches`` and ``chamber.wav``."""
    from scipy.io import wavfile

    from resotrack.plant import TS

    (tmp_path / "benches").symlink_to(ROOT / "benches")
    u, x = recording
    full_scale = 2.5  # V, the README's --scale 2.5
    pcm = np.round(np.column_stack([u, x]) / full_scale * 32767).astype(np.int16)
    wavfile.write(tmp_path / "chamber.wav", round(1 / TS), pcm)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def _run_item(item: Item):
    for command in item.texts:
        if command in SKIP:
            continue
        argv = argv_of(command)
        assert main(argv) == 0, f"{item.id}: {command!r} (run as resotrack {' '.join(argv)})"


@pytest.mark.parametrize("item", [i for i in ITEMS if i.kind == "commands"], ids=lambda i: i.id)
def test_commands(item, folder):
    if all(c in SKIP for c in item.texts):
        pytest.skip("; ".join(SKIP[c] for c in item.texts))
    _run_item(item)


@pytest.mark.parametrize("item", [i for i in ITEMS if i.kind == "synopsis"], ids=lambda i: i.id)
def test_synopsis(item):
    words = _program_args(item.texts[0].split())
    command = next((w for w in words if not w.startswith(("-", "["))), None)
    parser = cli._parser()
    if command is None or command not in cli.COMMANDS:
        known = {o for a in parser._actions for o in a.option_strings}
    else:
        sub = next(a for a in parser._actions if a.dest == "command").choices[command]
        known = {o for a in sub._actions for o in a.option_strings}
    named = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", item.texts[0]))
    assert command is None or command in cli.COMMANDS, f"{item.id}: no subcommand {command!r}"
    assert named <= known, f"{item.id}: {sorted(named - known)} not options of resotrack {command}"


@pytest.mark.parametrize("doc", [d for d in DOCUMENTS if any(i.doc == d and i.kind == "python" for i in ITEMS)],
                         ids=lambda d: d.name)
def test_python_blocks(doc, folder, recording):
    if "results.parquet" in "".join(t for i in ITEMS if i.doc == doc and i.kind == "python" for t in i.texts):
        assert main(["evaluate", "--profiles", "full-cycle", "--floors", "0", "--seeds", "1", "--trackers", "pll",
                     "--duration", "35", "--jobs", "1"]) == 0
    u, x = recording
    half = len(u) // 2
    namespace = {"u": u, "x": x, "chunks": [(u[:half], x[:half]), (u[half:], x[half:])]}
    for item in (i for i in ITEMS if i.doc == doc and i.kind == "python"):
        for n, block in enumerate(item.texts):
            exec(compile(block, f"{doc.name} python block {n + 1}", "exec"), namespace)


def test_collector_finds_the_readmes_examples():
    """The collector sees what a reader sees (a parser that finds nothing would pass everything)."""
    readme = [i for i in ITEMS if i.doc.name == "README.md"]
    commands = [c for i in readme if i.kind == "commands" for c in i.texts]
    assert sum(len(i.texts) for i in readme if i.kind == "python") >= 3
    for expected in ("resotrack run", "resotrack --version", "python -m resotrack --help",
                     "resotrack track out/thermal.npz --tracker robust --precision f32"):
        assert expected in commands, expected
    assert {i.texts[0].split()[1] for i in readme if i.kind == "synopsis"} >= set(cli.COMMANDS) - {"track"}
    everywhere = [c for i in ITEMS if i.kind == "commands" for c in i.texts]
    assert set(SKIP) <= set(everywhere), "a SKIP entry the documents no longer hold"
    assert argv_of("resotrack evaluate --profiles a,b --floors 0,1e-4 --seeds 5") == \
        ["evaluate", "--profiles", "a", "--floors", "0", "--seeds", "1", "--duration", "35"]


@pytest.mark.parametrize("command", sorted(SKIP))
def test_spec_loads(command):
    """A skipped sweep's spec still loads and expands (its keys and distributions are valid)."""
    from resotrack import sweep

    spec = sweep.load_spec(ROOT / shlex.split(command)[2])
    assert len(sweep.expand(spec)) > 0


def test_the_readme_is_short_and_links_every_doc():
    """issue 24 part 3: the README is what a newcomer reads in five minutes (at most 300
    lines), and it says where everything else is: a link to every docs/*.md."""
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 300
    unlinked = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if f"](docs/{p.name})" not in text]
    assert not unlinked, f"README.md links no {unlinked}: add a line to its 'Where everything else is'"
    for other in ("CHANGELOG.md", "CONTRIBUTING.md", "crates/resotrack-ffi/README.md"):
        assert f"]({other})" in text, other
