"""Sphinx helpers of the torchrl-r2 docs: the generated API pages, config tables and checks.

- ``api/_pages/*.rst`` are written before each build from the ``__all__`` of
  every ``torchrl_r2`` module: one page per subpackage (the root page takes the
  root's own modules), a section per module with its docstring and an
  autosummary table of the names documented there. An object exported under
  several paths is documented once (see :func:`canonical_paths`); the other
  sections link to it. A new public name needs no edit of the docs.
- ``.. config-fields:: torchrl_r2.R2DreamerConfig`` renders every field of a
  dataclass (name, type, default, the description from its ``Args:`` docstring
  section). Names, types and defaults come from ``dataclasses.fields``, so the
  table follows the code; a field missing from the docstring, a documented name
  that is no field, or a ``Defaults to ``X``.`` that disagrees with the field's
  default is a warning (an error in CI, which builds with ``-W``).
- ``.. method-settings::`` renders a ``config-fields`` table for the settings of every
  registered method (:data:`torchrl_r2.methods.METHODS`), in registration order, each
  under its ``model/method`` option: a method added to the package needs no edit here.
- ``.. yaml-files:: ../examples/configs`` includes every YAML file under a
  folder, the folder's own first, then each subfolder's, sorted by name.
- Every name in the ``__all__`` of every ``torchrl_r2`` module must end up
  documented once, under one of its import paths; a missing one or one
  documented twice is a warning (a check of the generated pages).
- Docstrings are tidied for napoleon (:func:`normalise_fields`), a NamedTuple's
  field accessors are left out, and a class whose ``__new__`` hides its
  constructor (TorchRL's losses) shows ``__init__``'s signature.
- A cross-reference to any import path of a documented object resolves to the
  page that documents it (``torchrl_r2.objectives.barlow_twins.BarlowTwinsWorldModelLoss``
  finds ``torchrl_r2.objectives.BarlowTwinsWorldModelLoss``); one to a
  ``torchrl_r2`` name that does not exist is a warning.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import inspect
import pkgutil
import re
import textwrap
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.ext import autosummary
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.inspect import stringify_signature
from sphinx.util.nodes import make_refnode

PACKAGE = "torchrl_r2"
logger = logging.getLogger(__name__)

_SECTION = re.compile(r"^(Args|Arguments|Attributes|Keyword Args|Returns|Raises|Examples?|Notes?):\s*$")
_ENTRY = re.compile(r"^(?P<names>\*{0,2}[A-Za-z_][\w, *]*?)\s*(\((?P<type>[^)]*)\))?:\s?(?P<text>.*)$")
_DEFAULT = re.compile(r"Defaults to ``(?P<value>[^`]*)``")
_IMMUTABLE = (str, bytes, int, float, bool, tuple, frozenset, type(None))


# ------------------------------------------------------------------ config tables
def docstring_args(obj: object) -> dict[str, str]:
    """``{name: description}`` of the first-level entries of a Google ``Args:`` section."""
    lines = (inspect.getdoc(obj) or "").splitlines()
    entries: dict[str, list[str]] = {}
    inside, current, indent = False, None, None
    for line in lines:
        stripped = line.strip()
        if _SECTION.match(line):
            inside, current, indent = line.startswith("Args") or line.startswith("Arguments"), None, None
            continue
        if not inside or not stripped:
            continue
        depth = len(line) - len(line.lstrip())
        if indent is None:
            indent = depth
        if depth == indent and (match := _ENTRY.match(stripped)):
            current = [match.group("text")]
            for name in match.group("names").split(","):
                entries[name.strip()] = current
        elif current is not None and depth > indent:
            current.append(stripped)
    return {name: " ".join(text).strip() for name, text in entries.items()}


def _literal(text: str) -> object:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return inspect.Parameter.empty


def field_defaults_as_written(cls: type) -> dict[str, str]:
    """``{field: default as written in the class body}`` (``5e-4`` rather than ``0.0005``)."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    body = ast.parse(source).body[0].body
    return {
        node.target.id: ast.get_source_segment(source, node.value)
        for node in body
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.value is not None
    }


class ConfigFields(SphinxDirective):
    """A table of every field of a dataclass, from the code (see the module docstring)."""

    required_arguments = 1
    has_content = False

    def run(self) -> list[nodes.Node]:
        path = self.arguments[0]
        cls = resolve(path)
        if cls is None or not dataclasses.is_dataclass(cls):
            raise self.error(f"config-fields: {path} is not an importable dataclass.")
        self.env.note_dependency(inspect.getsourcefile(cls))
        described = docstring_args(cls)
        written = field_defaults_as_written(cls)
        fields = dataclasses.fields(cls)
        location = self.get_location()
        for name in sorted(set(described) - {f.name for f in fields}):
            logger.warning(f"{path}: the docstring documents {name!r}, which is not a field", location=location)
        rows = []
        for field in fields:
            default = field.default
            if default is dataclasses.MISSING and field.default_factory is not dataclasses.MISSING:
                default = field.default_factory()
            text = described.get(field.name)
            if text is None:
                logger.warning(f"{path}: field {field.name!r} is missing from the Args: docstring", location=location)
                text = ""
            stated = _DEFAULT.search(text)
            if stated and (value := _literal(stated.group("value"))) is not inspect.Parameter.empty:
                if value != default:
                    logger.warning(
                        f"{path}.{field.name}: the docstring says the default is {stated.group('value')}, "
                        f"the field's is {default!r}",
                        location=location,
                    )
                # The default has its own column; keep any explanation that follows it.
                if text[stated.end() :].strip() in ("", "."):
                    text = text[: stated.start()].rstrip()
            shown = "(required)" if default is dataclasses.MISSING else f"``{written.get(field.name, repr(default))}``"
            rows.append((f"``{field.name}``", f"``{field.type}``", shown, text))
        lines = [".. list-table::", "   :header-rows: 1", "   :widths: 18 14 14 54", ""]
        for row in (("field", "type", "default", "description"), *rows):
            lines.append(f"   * - {row[0]}")
            lines.extend(f"     - {cell}" if cell else "     -" for cell in row[1:])
        container = nodes.container(classes=["config-fields"])
        # Short references in the descriptions (:data:`MODEL_SIZES`) resolve in the class's module.
        context = self.env.ref_context
        previous = context.get("py:module")
        context["py:module"] = cls.__module__
        try:
            self.state.nested_parse(StringList(lines, source=f"<config-fields {path}>"), self.content_offset, container)
        finally:
            if previous is None:
                context.pop("py:module", None)
            else:
                context["py:module"] = previous
        return [container]


class MethodSettings(SphinxDirective):
    """One ``config-fields`` table per registered method's settings, under its ``model/method`` option."""

    def run(self) -> list[nodes.Node]:
        from torchrl_r2.methods import METHODS

        lines: list[str] = []
        for method in METHODS.values():
            settings = method.settings
            lines += [
                f".. rubric:: ``model/method={method.name}`` ({method.title})",
                "",
                f".. config-fields:: {settings.__module__}.{settings.__name__}",
                "",
            ]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="<method-settings>"), self.content_offset, container)
        return container.children


class YamlFiles(SphinxDirective):
    """``literalinclude`` every ``*.yaml`` under a folder (relative to this document), folder by folder."""

    required_arguments = 1

    def run(self) -> list[nodes.Node]:
        folder = (Path(self.env.doc2path(self.env.docname)).parent / self.arguments[0]).resolve()
        files = sorted(folder.rglob("*.yaml"), key=lambda f: (len(f.relative_to(folder).parts), str(f)))
        if not files:
            raise self.error(f"yaml-files: no YAML file under {folder}.")
        lines: list[str] = []
        for file in files:
            self.env.note_dependency(str(file))
            relative = file.relative_to(folder).as_posix()
            lines += [
                f".. rubric:: ``{relative}``",
                "",
                f".. literalinclude:: {(Path(self.arguments[0]) / relative).as_posix()}",
                "   :language: yaml",
                "",
            ]
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source="<yaml-files>"), self.content_offset, container)
        return container.children


# ------------------------------------------------------------------ public names
def resolve(path: str) -> object | None:
    """The object a dotted path names (module, then attributes), or ``None``."""
    parts = path.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        for attribute in parts[cut:]:
            try:
                obj = getattr(obj, attribute)
            except AttributeError:
                return None
        return obj
    return None


def _identity(obj: object, name: str) -> tuple:
    # Equal immutable values (an interned "pixels", a small int) are only the same
    # public name when the short name matches too.
    return (id(obj), name.rsplit(".", 1)[-1]) if isinstance(obj, _IMMUTABLE) else (id(obj),)


def public_names() -> dict[str, object]:
    """``{module.name: object}`` for every name in the ``__all__`` of every torchrl_r2 module."""
    names = {}
    for module_name in _modules():
        module = importlib.import_module(module_name)
        for name in getattr(module, "__all__", ()):
            names[f"{module_name}.{name}"] = getattr(module, name)
    return names


_DOCUMENTED: dict[tuple, str] = {}  # identities hold for one process: rebuilt after each read


def _modules() -> list[str]:
    package = importlib.import_module(PACKAGE)
    return [PACKAGE] + [info.name for info in pkgutil.walk_packages(package.__path__, f"{PACKAGE}.")]


def _is_package(module_name: str) -> bool:
    return hasattr(importlib.import_module(module_name), "__path__")


def canonical_paths(names: dict[str, object]) -> dict[tuple, str]:
    """Identity -> the one ``module.name`` under which an object is documented.

    A class or function goes under the shortest path of a subpackage that exports
    it (``torchrl_r2.objectives.BarlowTwinsWorldModelLoss``), else the shortest
    path (``torchrl_r2.make_agent``); a constant goes under its deepest path, the
    module that defines it and holds its ``#:`` comment.
    """
    paths: dict[tuple, list[str]] = {}
    for name, obj in names.items():
        paths.setdefault(_identity(obj, name), []).append(name)
    chosen = {}
    for key, options in paths.items():
        obj = names[options[0]]
        if inspect.isclass(obj) or inspect.isroutine(obj):
            in_subpackages = [n for n in options if n.count(".") > 1 and _is_package(n.rsplit(".", 1)[0])]
            chosen[key] = min(in_subpackages or options, key=lambda n: (n.count("."), options.index(n)))
        else:
            chosen[key] = max(options, key=lambda n: (n.count("."), -options.index(n)))
    return chosen


def _heading(text: str, underline: str) -> list[str]:
    return [text, underline * len(text), ""]


def api_pages() -> dict[str, str]:
    """The reST of one page per subpackage of torchrl_r2 (the root page takes the root's modules)."""
    names = public_names()
    canonical = canonical_paths(names)
    pages: dict[str, list[str]] = {}
    for module_name in _modules():
        parts = module_name.split(".")
        page = ".".join(parts[:2]) if len(parts) > 1 and _is_package(".".join(parts[:2])) else PACKAGE
        lines = pages.setdefault(page, _heading(page, "="))
        if module_name != page:
            lines += _heading(module_name, "-")
        lines += [f".. automodule:: {module_name}", "", f".. currentmodule:: {module_name}", ""]
        module = importlib.import_module(module_name)
        own, elsewhere = [], []
        for name in getattr(module, "__all__", ()):
            home = canonical[_identity(getattr(module, name), f"{module_name}.{name}")]
            (own if home == f"{module_name}.{name}" else elsewhere).append((name, home))
        if own:
            lines += [".. autosummary::", "   :toctree: ../generated", "   :nosignatures:", ""]
            lines += [f"   {name}" for name, _ in own] + [""]
        if elsewhere:
            links = ", ".join(f":obj:`{name} <{home}>`" for name, home in elsewhere)
            lines += [f"Also exported here: {links}.", ""]
    return {page: "\n".join(lines) for page, lines in pages.items()}


def write_api_pages(app: Sphinx, config) -> None:
    """Write ``api/_pages/*.rst`` from the ``__all__`` of every module, before Sphinx looks for sources."""
    folder = Path(app.srcdir) / "api" / "_pages"
    folder.mkdir(parents=True, exist_ok=True)
    pages = api_pages()
    for stale in set(folder.glob("*.rst")) - {folder / f"{page}.rst" for page in pages}:
        stale.unlink()
    for page, text in pages.items():
        path = folder / f"{page}.rst"
        if not path.exists() or path.read_text() != text:
            path.write_text(text)


def _documented(env) -> dict[tuple, str]:
    """Identity -> documented name of every Python object the docs describe."""
    if not _DOCUMENTED:
        for name in env.get_domain("py").objects:
            obj = resolve(name)
            if obj is not None:
                _DOCUMENTED.setdefault(_identity(obj, name), name)
    return _DOCUMENTED


def check_public_names(app: Sphinx, env) -> None:
    """Warn about public names without documentation, and objects documented twice."""
    _DOCUMENTED.clear()
    py_objects = env.get_domain("py").objects
    documented: dict[tuple, list[str]] = {}
    for name, entry in py_objects.items():
        if entry.objtype in ("module",) or entry.aliased:
            continue
        obj = resolve(name)
        parent = resolve(name.rsplit(".", 1)[0]) if "." in name else None
        if obj is not None and inspect.ismodule(parent):
            documented.setdefault(_identity(obj, name), []).append(name)
    for names in documented.values():
        if len(names) > 1:
            logger.warning(f"documented more than once: {', '.join(sorted(names))} (keep one)")
    missing = [name for name, obj in public_names().items() if _identity(obj, name) not in documented]
    if missing:
        logger.warning(
            f"{len(missing)} public name(s) have no API entry (add them to an autosummary "
            f"table of docs/api/): {', '.join(sorted(missing))}"
        )


def resolve_alias(app: Sphinx, env, node: nodes.Element, contnode: nodes.Node) -> nodes.Node | None:
    """Resolve a reference to any import path of a documented torchrl_r2 object."""
    if node.get("refdomain") != "py" or node.get("refspecific"):
        return None
    target = node["reftarget"]
    module, cls = node.get("py:module"), node.get("py:class")
    candidates = [target]
    if module:
        candidates.append(f"{module}.{target}")
        if cls:
            candidates.append(f"{module}.{cls}.{target}")
    ours = [c for c in candidates if c == PACKAGE or c.startswith(f"{PACKAGE}.")]
    if not ours:
        return None
    documented = _documented(env)
    py_objects = env.get_domain("py").objects
    for candidate in ours:
        obj = resolve(candidate)
        if obj is None:
            continue
        name = documented.get(_identity(obj, candidate))
        if name is None:
            return None  # a real but undocumented (private) object: plain text
        entry = py_objects[name]
        return make_refnode(app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name)
    if target.startswith(f"{PACKAGE}."):
        logger.warning(f"reference to {target}, which does not exist", location=node)
    return None


# ------------------------------------------------------------------ docstring rendering
def normalise_fields(app: Sphinx, what: str, name: str, obj: object, options, lines: list[str]) -> None:
    """Tidy ``Args:`` and ``Attributes:`` entries before napoleon reads them.

    Napoleon reads ``a, b, c: text`` as one entry for several names only when the
    names share a line, and a continuation line only when it is indented deeper
    than its entry. Some of our entries wrap their names after a comma, or
    continue their text at the entry's own indent; both are joined to the entry.
    """
    inside, indent = False, None
    index = 0
    while index < len(lines):
        line = lines[index]
        stripped = line.strip()
        depth = len(line) - len(line.lstrip())
        if _SECTION.match(stripped) and depth == 0:
            inside, indent = stripped in ("Args:", "Arguments:", "Keyword Args:", "Attributes:"), None
        elif inside and stripped:
            if depth == 0:  # the section ended without a header
                inside = False
                index += 1
                continue
            indent = depth if indent is None else indent
            following = lines[index + 1] if index + 1 < len(lines) else ""
            if depth == indent and stripped.endswith(",") and ":" not in stripped:
                if len(following) - len(following.lstrip()) == indent:
                    lines[index] = f"{line} {following.strip()}"
                    del lines[index + 1]
                    continue
            if depth == indent and index > 0 and not _ENTRY.match(stripped):
                lines[index] = " " * 4 + line  # text of the entry above
        index += 1


def skip_tuple_fields(app: Sphinx, what: str, name: str, obj: object, skip: bool, options) -> bool | None:
    """Leave out a NamedTuple's generated field accessors: its ``Attributes:`` section documents them."""
    if (getattr(obj, "__doc__", None) or "").startswith("Alias for field number"):
        return True
    return None


class _SourceText:
    """A default value shown as written in the source (``5e-4``, not ``0.0005``)."""

    def __init__(self, text: str):
        self.text = text

    def __repr__(self) -> str:
        return self.text


def constructor_signature(app: Sphinx, what: str, name: str, obj: object, options, signature, return_annotation):
    """Show ``__init__``'s signature for classes whose ``__new__`` takes ``(*args, **kwargs)``.

    TorchRL's ``LossModule`` defines such a ``__new__``, which autodoc reads before
    ``__init__``, so every loss would be listed as ``Loss(*args, **kwargs)``.
    """
    if what != "class" or signature != "(*args, **kwargs)" or not inspect.isfunction(obj.__init__):
        return None
    init = obj.__init__
    parameters = list(inspect.signature(init).parameters.values())[1:]
    try:
        source = inspect.getsource(init)
        tree = ast.parse(textwrap.dedent(source))
    except (OSError, TypeError, SyntaxError):
        tree = None
    if tree is not None:
        arguments = tree.body[0].args
        positional = arguments.posonlyargs + arguments.args
        written = dict(
            zip([a.arg for a in positional[len(positional) - len(arguments.defaults) :]], arguments.defaults)
        )
        written.update({a.arg: d for a, d in zip(arguments.kwonlyargs, arguments.kw_defaults) if d is not None})
        dedented = textwrap.dedent(source)
        parameters = [
            p.replace(default=_SourceText(ast.get_source_segment(dedented, written[p.name])))
            if p.name in written
            else p
            for p in parameters
        ]
    return stringify_signature(inspect.Signature(parameters), show_return_annotation=False), return_annotation


def setup(app: Sphinx) -> dict:
    # Autosummary's table shows a docstring's first sentence and ends it at ". " unless the text
    # ends with a known abbreviation: our summaries cite equations as "(``eq:bt_loss``, Eq. 5)".
    autosummary.WELL_KNOWN_ABBREVIATIONS = (*autosummary.WELL_KNOWN_ABBREVIATIONS, "Eq.")
    app.connect("config-inited", write_api_pages)
    app.add_directive("config-fields", ConfigFields)
    app.add_directive("method-settings", MethodSettings)
    app.add_directive("yaml-files", YamlFiles)
    app.connect("autodoc-process-docstring", normalise_fields, priority=400)  # napoleon: 500
    app.connect("autodoc-skip-member", skip_tuple_fields)
    app.connect("autodoc-process-signature", constructor_signature)
    app.connect("env-check-consistency", check_public_names)
    app.connect("missing-reference", resolve_alias)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
