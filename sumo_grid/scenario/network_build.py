"""Build SUMO networks from plain XML with the ``netconvert`` that the SUMO wheel ships."""

from __future__ import annotations

import re
import subprocess
import tempfile
from pathlib import Path

from sumo_grid.scenario.errors import ScenarioError
from sumo_grid.sumo_home import sumo_binary, sumo_environment

# netconvert writes a comment with the build time and the absolute paths; drop it so that a
# rebuild is byte-identical and no machine's paths land in the repository.
_HEADER_COMMENT = re.compile(r"<!-- generated on .*?-->\s*", re.DOTALL)


def build_network(nodes: Path, edges: Path, out: Path, connections: Path | None = None,
                  options: Path | None = None) -> Path:
    """Run netconvert on plain-XML ``nodes`` and ``edges`` (and ``connections``, with the
    options of the netconvert configuration ``options``); write ``out`` atomically."""
    extra: list[str] = []
    if options is not None:
        extra += ["-c", str(options)]
    if connections is not None:
        extra += ["-x", str(connections)]
    for src in (nodes, edges, *(p for p in (connections, options) if p is not None)):
        if not src.is_file():
            raise ScenarioError(src, None, None, "plain-XML network source not found",
                                "author NAME.nod.xml and NAME.edg.xml side by side")
    with tempfile.TemporaryDirectory() as tmp:
        raw = Path(tmp) / out.name
        proc = subprocess.run(
            [sumo_binary("netconvert"), *extra, "-n", str(nodes), "-e", str(edges),
             "-o", str(raw),
             "--no-warnings", "--xml-validation", "never"],
            capture_output=True, text=True, env=sumo_environment(), check=False,
        )
        if proc.returncode != 0:
            first = (proc.stderr or proc.stdout).strip().splitlines()
            raise ScenarioError(edges, None, None, f"netconvert failed: "
                                f"{first[0] if first else 'no output'}",
                                "fix the plain-XML network sources")
        text = _HEADER_COMMENT.sub("", raw.read_text(), count=1)
    partial = out.with_suffix(out.suffix + ".partial")
    partial.write_text(text)
    partial.replace(out)
    return out


def build_sources(folder: Path, name: str, out: Path) -> Path:
    """Build network ``name`` from its plain-XML sources in ``folder``: ``NAME.nod.xml``,
    ``NAME.edg.xml`` and, where present, ``NAME.con.xml`` (lane connections) and
    ``NAME.netccfg`` (netconvert options)."""
    optional = {suffix: folder / f"{name}{suffix}" for suffix in (".con.xml", ".netccfg")}
    return build_network(folder / f"{name}.nod.xml", folder / f"{name}.edg.xml", out,
                         connections=optional[".con.xml"] if optional[".con.xml"].is_file()
                         else None,
                         options=optional[".netccfg"] if optional[".netccfg"].is_file()
                         else None)
