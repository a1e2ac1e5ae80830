"""``ela <command> --help`` of the config commands, read from the source: no torch, ray or MuJoCo.

A config command's module imports its config dataclasses, which live beside the code they configure
and so pull in torch, open_clip and ray (8-15 s); its --help needs none of that. The help is read from
the source instead: the flags from the module's ``configure(parser)`` compiled on its own (the module
is imported after all when ``configure`` uses more than argparse), the ``key=value`` keys with their
types, defaults and comments from the config dataclass and the dataclasses it nests, and the preset
names from the pipeline's ``conf/`` folder. tests/orchestration/test_cli.py checks the keys and the
literal defaults against the imported dataclasses.
"""

from __future__ import annotations

import argparse
import ast
import functools
import importlib
import importlib.util
import io
import tokenize
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

_FACTORIES = {"list": "[]", "dict": "{}", "set": "set()", "tuple": "()"}  # default_factory=list -> []
# platform/checks.py: constructors that declare a field's range with its default
_CHECKS = {"between", "at_least", "above", "fraction", "probability", "non_empty"}


@dataclass(frozen=True)
class ConfigKey:
    """One ``key=value`` a config command takes."""

    key: str  # dotted, as on the command line: model.clip.name
    type: str  # the annotation as written: int, list[str], str | None
    default: str  # the default as written ('ela-tiny', list(TASKS)), with a factory's arguments applied
    comment: str  # the field's comment in the source ("" when it has none)
    section: bool = False  # a nested dataclass: its own keys follow under key.*


@dataclass
class _Module:
    name: str
    path: Path
    tree: ast.Module
    comments: dict[int, str]  # line -> the comment on it
    comment_lines: set[int]  # the lines that hold a comment and nothing else
    imports: dict[str, tuple[str, str]]  # local name -> (ela module, name there)
    classes: dict[str, ast.ClassDef]


def source_path(module: str) -> Path:
    """The source file of ``ela.<layer>.<...>``, found without importing it or its parent packages
    (only the layer package is looked up; layer ``__init__`` files are empty)."""
    parts = module.split(".")
    spec = importlib.util.find_spec(".".join(parts[:2]))
    if parts[0] != "ela" or spec is None or not spec.submodule_search_locations:
        raise LookupError(f"{module}: not a module of an ela layer")
    base = Path(next(iter(spec.submodule_search_locations))).joinpath(*parts[2:])
    path = base.with_suffix(".py") if base.with_suffix(".py").is_file() else base / "__init__.py"
    if not path.is_file():
        raise LookupError(f"{module}: no source file at {base}.py or {base}/__init__.py")
    return path


@functools.cache
def _parse(module: str) -> _Module:
    path = source_path(module)
    text = path.read_text()
    tree = ast.parse(text, filename=str(path))
    tokens = [t for t in tokenize.generate_tokens(io.StringIO(text).readline) if t.type == tokenize.COMMENT]
    comments = {t.start[0]: t.string.lstrip("#").strip() for t in tokens}
    comment_lines = {t.start[0] for t in tokens if t.line.lstrip().startswith("#")}
    imports = {
        alias.asname or alias.name: (node.module, alias.name)
        for node in ast.walk(tree)
        if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("ela.")
        for alias in node.names
    }
    classes = {node.name: node for node in tree.body if isinstance(node, ast.ClassDef)}
    return _Module(module, path, tree, comments, comment_lines, imports, classes)


def _find_class(module: str, name: str) -> tuple[_Module, ast.ClassDef] | None:
    """The class ``name`` as seen from ``module`` (defined there or imported from an ela module)."""
    m = _parse(module)
    if name in m.classes:
        return m, m.classes[name]
    if name in m.imports:
        return _find_class(*m.imports[name])
    return None


def _is_dataclass(cls: ast.ClassDef) -> bool:
    def name(node: ast.expr) -> str:
        node = node.func if isinstance(node, ast.Call) else node
        return node.attr if isinstance(node, ast.Attribute) else getattr(node, "id", "")

    return any(name(d) == "dataclass" for d in cls.decorator_list)


def _dataclass(m: _Module, node: ast.expr | None) -> tuple[_Module, ast.ClassDef] | None:
    """The dataclass a Name (or a string annotation) refers to in ``m``, or None."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        node = ast.parse(node.value, mode="eval").body
    if not isinstance(node, ast.Name):
        return None
    found = _find_class(m.name, node.id)
    return found if found is not None and _is_dataclass(found[1]) else None


def _fields(m: _Module, cls: ast.ClassDef) -> dict[str, tuple[_Module, ast.AnnAssign, str]]:
    """name -> (module, field, comment) in dataclass order: the bases' first, a redefinition keeping
    its place."""
    out: dict[str, tuple[_Module, ast.AnnAssign, str]] = {}
    for base in cls.bases:
        found = _dataclass(m, base)
        if found is not None:
            out.update(_fields(*found))
    for node, after in zip(cls.body, [*cls.body[1:], None], strict=True):
        field = isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)
        if field and "ClassVar" not in ast.unparse(node.annotation):
            out[node.target.id] = (m, node, _comment(m, node, after))
    return out


def _own_comment(m: _Module, node: ast.stmt) -> str:
    return next((m.comments[n] for n in (node.lineno, node.end_lineno) if n in m.comments), "")


def _comment(m: _Module, node: ast.AnnAssign, after: ast.stmt | None) -> str:
    """The field's own comment, with the comment lines below it that continue it (those above a next
    field that has its own comment); without one, the comment lines right above the field."""
    own = _own_comment(m, node)
    if own:
        below, line = [], (node.end_lineno or node.lineno) + 1
        while line in m.comment_lines:
            below.append(m.comments[line])
            line += 1
        continues = after is None or not isinstance(after, ast.AnnAssign) or _own_comment(m, after)
        return " ".join([own, *below]) if continues else own
    above, line = [], node.lineno - 1
    while line in m.comment_lines:
        above.insert(0, m.comments[line])
        line -= 1
    return " ".join(above)


def _field_call(value: ast.expr | None) -> dict[str, ast.expr]:
    """The keywords of ``field(...)`` or of a range constructor of platform/checks.py (``at_least(1,
    default=3)``, its ``factory=`` read as ``default_factory``); empty for a plain default."""
    if not isinstance(value, ast.Call):
        return {}
    name = getattr(value.func, "id", getattr(value.func, "attr", ""))
    keywords = {k.arg: k.value for k in value.keywords if k.arg}
    if name in _CHECKS and "factory" in keywords:
        keywords["default_factory"] = keywords.pop("factory")
    return keywords if name == "field" or name in _CHECKS else {}


def _factory(node: ast.expr | None) -> tuple[ast.expr, dict[str, ast.expr]] | None:
    """(the class called, its keyword arguments) of a default factory: ``X``, ``lambda: X(a=1)`` or
    ``X(a=1)`` (as a keyword of another factory); None for anything else."""
    if isinstance(node, ast.Lambda):
        node = node.body
    if isinstance(node, ast.Name):
        return node, {}
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.args:
        return node.func, {k.arg: k.value for k in node.keywords if k.arg}
    return None


def _default_text(value: ast.expr | None) -> str:
    if value is None:
        return "(required)"
    kw = _field_call(value)
    if not kw:
        return ast.unparse(value)
    if "default" in kw:
        return ast.unparse(kw["default"])
    factory = kw.get("default_factory")
    if isinstance(factory, ast.Lambda):
        return ast.unparse(factory.body)
    if isinstance(factory, ast.Name):
        return _FACTORIES.get(factory.id, f"{factory.id}()")
    return "(required)" if factory is None else ast.unparse(factory) + "()"


def _keys(
    m: _Module, cls: ast.ClassDef, prefix: str, given: dict[str, ast.expr], given_in: _Module
) -> list[ConfigKey]:
    """The keys of ``cls`` (in ``m``) under ``prefix``; ``given``: a factory's keyword arguments,
    written in ``given_in``, which win over the fields' own defaults."""
    out: list[ConfigKey] = []
    for name, (fm, node, comment) in _fields(m, cls).items():
        value = given.get(name)
        written_in = fm if value is None else given_in
        nested = _dataclass(fm, node.annotation)
        made = _factory(value if value is not None else _field_call(node.value).get("default_factory"))
        if nested is not None and made is not None:
            sub = _dataclass(written_in, made[0]) or nested  # the factory may build a subclass
            out.append(ConfigKey(prefix + name, ast.unparse(node.annotation), "", comment, section=True))
            out += _keys(*sub, f"{prefix}{name}.", made[1], written_in)
            continue
        default = ast.unparse(value) if value is not None else _default_text(node.value)
        out.append(ConfigKey(prefix + name, ast.unparse(node.annotation), default, comment))
    return out


def config_keys(ref: str) -> list[ConfigKey]:
    """Every ``key=value`` of the config dataclass ``ref`` ("ela.module:Class"), nested keys dotted,
    read from the source."""
    module, _, name = ref.partition(":")
    found = _find_class(module, name)
    if found is None or not _is_dataclass(found[1]):
        raise LookupError(f"{ref}: no dataclass {name!r} in {source_path(module)} or what it imports")
    return _keys(*found, "", {}, found[0])


def format_keys(keys: list[ConfigKey]) -> str:
    """One line per key, ``  key: type = default  # comment``, and per section ``  key: Type  # comment``."""
    lines = []
    for k in keys:
        line = f"  {k.key}: {k.type}" + ("" if k.section else f" = {k.default}")
        lines.append(f"{line}  # {k.comment}" if k.comment else line)
    return "\n".join(lines)


def static_configure(module: str) -> Callable[[argparse.ArgumentParser], None] | None:
    """``module``'s ``configure(parser)`` compiled from its source alone, with only argparse in its
    globals; None when it has none or it needs the module's other names (then import the module)."""
    m = _parse(module)
    node = next((n for n in m.tree.body if isinstance(n, ast.FunctionDef) and n.name == "configure"), None)
    if node is None:
        return None
    namespace: dict = {"argparse": argparse, "__name__": module}
    # compiled here, so under this module's `from __future__ import annotations`: hints stay unevaluated
    code = compile(ast.Module([node], []), str(m.path), "exec")

    def configure(parser: argparse.ArgumentParser) -> None:
        namespace["configure"](parser)

    try:
        exec(code, namespace)
        configure(argparse.ArgumentParser())  # a dry run: a name it lacks raises NameError here
    except NameError:
        return None
    return configure


def command_help(prog: str, description: str, module: str, config: str, presets: str = "") -> str:
    """The --help of the config command ``prog`` (module ``module``): its flags (argparse), the presets
    of pipeline ``presets`` (none when "") and the keys of the config dataclass ``config``."""
    from ela.orchestration.commands.key_value import NOTE
    from ela.platform.config import list_presets, preset_dir

    configure = static_configure(module) or importlib.import_module(module).configure
    parser = argparse.ArgumentParser(
        prog=prog, description=description, epilog=NOTE, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    configure(parser)
    parts = [parser.format_help().rstrip()]
    if presets:
        folder = preset_dir(presets)
        parts.append(f"presets (preset=NAME, from {folder}): {', '.join(list_presets(presets)) or 'none'}")
    heading = f"keys of {config.partition(':')[2]} (key=value; type = default  # what it is):"
    parts.append(f"{heading}\n{format_keys(config_keys(config))}")
    return "\n\n".join(parts) + "\n"
