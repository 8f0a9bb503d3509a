"""The command line's reference, read from the typed schema itself.

Every field of ``schema.py`` carries its docstring on the line after it (cleanrl's style);
Python keeps no such docstrings at run time, so they are read from the source with ``ast``.
Config groups are the folders of YAML files beside the schema (``budget/``, ``grid/``).
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import itertools
import textwrap
import typing
from importlib import resources
from typing import Any

from omegaconf import DictConfig, OmegaConf


def field_docs(cls: type) -> dict[str, str]:
    """``{field: docstring}`` of a dataclass, from the string that follows each field."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in itertools.pairwise(body):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def keys(cls: type, prefix: str = "") -> list[tuple[str, str]]:
    """Every leaf key of the schema ``cls`` as ``(dotted.key, docstring)``, in order;
    a section (a dataclass field) contributes its own keys, headed by its class docstring."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, str]] = []
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            doc = " ".join((inspect.getdoc(kind) or "").split())
            out.append((f"{prefix}{f.name}.", docs.get(f.name, doc)))
            out.extend(keys(kind, f"{prefix}{f.name}."))
        else:
            out.append((f"{prefix}{f.name}", docs.get(f.name, "")))
    return out


def config_groups() -> dict[str, tuple[str, list[str]]]:
    """``{group: (default option, [options])}`` of the Hydra groups that ``config.yaml``'s
    defaults list chooses from (folders of YAML files beside it; other YAML folders, such
    as GRID's presets in ``grid/``, are read by their stage, not chosen here)."""
    root = resources.files("sumo_grid.conf")
    groups = {}
    for entry in OmegaConf.create(root.joinpath("config.yaml").read_text()).defaults:
        if not OmegaConf.is_dict(entry):
            continue
        for group, default in entry.items():
            folder = root.joinpath(str(group))
            options = sorted(e.name[:-5] for e in folder.iterdir() if e.name.endswith(".yaml"))
            groups[str(group)] = (str(default), options)
    return groups


def _flow(value: Any) -> str:
    """A value as it is written on the command line: ``[a,b]``, ``{k: v}``, ``null``."""
    if isinstance(value, list):
        return "[" + ",".join(_flow(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_flow(v)}" for k, v in value.items()) + "}"
    return "null" if value is None else str(value)


def _value(tree: dict[str, Any], key: str) -> str:
    node: Any = tree
    for part in key.split("."):
        node = node[part]
    return _flow(node)


def reference(schema: type, cfg: DictConfig, stages: dict[str, str], width: int = 92) -> str:
    """The ``--help`` text: groups, stages, then every key with its default and docstring.

    ``cfg`` is the composed default config, ``stages`` each stage's one-line description.
    """
    wrap = textwrap.TextWrapper(width=width, initial_indent=" " * 6,
                                subsequent_indent=" " * 6)
    tree = OmegaConf.to_container(cfg, resolve=False)
    lines = ["config groups (GROUP=OPTION):"]
    for group, (default, options) in config_groups().items():
        lines += textwrap.wrap(f"{group}={'|'.join(options)}  (default {default})", width,
                               initial_indent="  ", subsequent_indent=" " * 6)
    lines += ["", "stages (stages=[a,b]; empty: all, in this order):"]
    lines += [f"  {name:<11} {doc}" for name, doc in stages.items()]
    lines += ["", "keys (key=value; a list as [a,b]; a new dict key as +key=value):"]
    for key, doc in keys(schema):
        if key.endswith("."):
            lines += ["", f"  {key[:-1]}: {doc}"]
            continue
        lines.append(f"  {key} = {_value(tree, key)}")
        if doc:
            lines += wrap.wrap(doc)
    return "\n".join(lines)


__all__ = ["config_groups", "field_docs", "keys", "reference"]
