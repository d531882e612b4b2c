"""Writes the Reference section of docs/api.md from the public signatures and their docstrings.

    python docs/api_reference.py           # rewrite the section
    python docs/api_reference.py --check   # exit 1 (and list why) when the page or a docstring is behind

The public surface is every name in the ``__all__`` of the modules below (classes: the constructor and
every public method that takes arguments; dataclasses: their fields). Each parameter's line comes from
the signature (name, default) and from the Google-style ``Args:`` entry of its docstring (the meaning,
with the unit in brackets as the docstrings write it); a parameter without an ``Args:`` entry is an
error, so a new parameter cannot go undocumented. ``tests/test_docs.py`` runs the check.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "api.md"
BEGIN = "<!-- reference: written by docs/api_reference.py from the signatures and docstrings; do not edit -->"
END = "<!-- end of the reference -->"
#: the public modules, in the order the page lists them
MODULES = (
    "qpik",
    "qpik.collision",
    "qpik.self_pairs",
    "qpik.closest_points",
    "qpik.rigid",
    "qpik.tasks",
    "qpik.constraints",
    "qpik.controllers",
    "qpik.geometry",
    "qpik.paths",
    "qpik.application",
)
#: the application's entry points for library users (its modules have no __all__ of their own)
APPLICATION = (
    ("qpik.scenarios", "load_scenario"),
    ("qpik.presets", "make_controller"),
    ("qpik.simulation", "simulate"),
    ("qpik.metrics", "compute_metrics"),
    ("qpik.runs", "prepare_run"),
    ("qpik.runs", "execute"),
    ("qpik.studies.compare", "compare"),
    ("qpik.studies.parallel", "run_tasks"),
)
#: names of ``qpik`` that are documented with the module that defines them, or are not callables
SKIP = {"__version__", "make_controller", "compute_metrics", "simulate", "load_scenario", "Trajectory"}
#: parameters with one meaning throughout the API, documented here once (a docstring entry overrides)
CONVENTIONAL = {
    "state": "the kinematics at the current configuration (a `KinematicState` of the same robot)",
    "dt": "the control period: the time one Δq spans [s]",
}
SECTION = re.compile(r"^\s*(Args|Arguments|Attributes|Returns|Raises|Yields|Example|Examples|Note|Notes):\s*$")


def public_objects() -> list[tuple[str, object]]:
    """(qualified name, object) of every public class and function, in page order, each once."""
    seen: set[int] = set()
    out = []
    for module_name in MODULES:
        if module_name == "qpik.application":
            pairs = [(f"{m}.{n}", getattr(importlib.import_module(m), n)) for m, n in APPLICATION]
        else:
            module = importlib.import_module(module_name)
            names = [n for n in module.__all__ if n not in SKIP] if module_name == "qpik" else module.__all__
            pairs = [(f"{module_name}.{n}", getattr(module, n)) for n in names]
        for name, obj in pairs:
            if (inspect.isclass(obj) or inspect.isfunction(obj)) and id(obj) not in seen:
                seen.add(id(obj))
                out.append((name, obj))
    return out


def arg_docs(doc: str | None) -> dict[str, str]:
    """The ``Args:`` (and, for dataclasses, ``Attributes:``) entries of a Google docstring: name → text."""
    entries: dict[str, str] = {}
    lines = inspect.cleandoc(doc or "").splitlines()
    current, indent, inside = None, None, False
    for line in lines:
        heading = SECTION.match(line)
        if heading:
            inside = heading.group(1) in ("Args", "Arguments", "Attributes")
            current, indent = None, None
            continue
        if not inside:
            continue
        if not line.strip():
            current = None
            continue
        width = len(line) - len(line.lstrip())
        entry = re.match(r"^\s*\*{0,2}(\w+(?:\s*,\s*\w+)*)(?:\s*\([^)]*\))?:\s*(.*)$", line)
        if entry and (indent is None or width <= indent):
            indent = width
            current = [n.strip() for n in entry.group(1).split(",")]
            for name in current:
                entries[name] = entry.group(2).strip()
        elif current is not None:
            for name in current:
                entries[name] += " " + line.strip()
    return entries


def parameters(obj: object, method: bool) -> list[inspect.Parameter]:
    """The parameters a user passes (self and cls left out; a dataclass field's factory as its value)."""
    try:
        params = list(inspect.signature(obj).parameters.values())
    except (TypeError, ValueError):
        return []
    if method and params and params[0].name in ("self", "cls"):
        params = params[1:]
    if inspect.isclass(obj) and dataclasses.is_dataclass(obj):
        factories = {
            f.name: f.default_factory for f in dataclasses.fields(obj) if f.default_factory is not dataclasses.MISSING
        }
        params = [p.replace(default=Factory(factories[p.name])) if p.name in factories else p for p in params]
    return params


def signature_text(name: str, params: list[inspect.Parameter]) -> str:
    parts, star = [], False
    for p in params:
        if p.kind is p.KEYWORD_ONLY and not star:
            parts.append("*")
            star = True
        prefix = "*" if p.kind is p.VAR_POSITIONAL else "**" if p.kind is p.VAR_KEYWORD else ""
        star = star or p.kind is p.VAR_POSITIONAL
        parts.append(prefix + p.name + ("" if p.default is p.empty else f"={default_text(p.default)}"))
    return f"{name}({', '.join(parts)})"


def default_text(value: object) -> str:
    if isinstance(value, Factory):
        value = value.make()
    if isinstance(value, float) and value != 0 and (abs(value) < 1e-3 or abs(value) >= 1e5):
        return f"{value:g}"
    if type(value).__name__ == "ndarray":
        return repr(value.tolist())  # type: ignore[attr-defined]
    if type(value).__module__.startswith("pinocchio") and hasattr(value, "name"):
        return f"pin.{type(value).__name__}.{value.name}"  # an enum value such as pin.ReferenceFrame.WORLD
    return repr(value)


@dataclasses.dataclass(frozen=True)
class Factory:
    """A dataclass field's default factory, shown as the value it makes."""

    make: object

    def __repr__(self) -> str:
        return default_text(self.make())  # type: ignore[operator]


def unit_of(text: str) -> str:
    """The unit the docstring gives in brackets ([m], [rad/s], [1/m²] ...), or ''."""
    units = re.findall(r"\[([^\[\]]{1,40})\]", text)
    return ", ".join(dict.fromkeys(u for u in units if not re.fullmatch(r"[\d, .:-]+", u)))


def table(params: list[inspect.Parameter], docs: dict[str, str], where: str, missing: list[str]) -> list[str]:
    rows = ["| parameter | default | unit | meaning |", "|---|---|---|---|"]
    for p in params:
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) and p.name not in docs:
            text = "passed on as they are"
        else:
            text = docs.get(p.name) or CONVENTIONAL.get(p.name, "")
            if not text:
                missing.append(f"{where}: parameter {p.name!r} has no Args entry in its docstring")
        default = "required" if p.default is p.empty else f"`{default_text(p.default)}`"
        cell = text.replace("|", "\\|")
        rows.append(f"| `{p.name}` | {default} | {unit_of(text)} | {cell} |")
    return rows


def summary(doc: str | None) -> str:
    """A docstring's first paragraph, on one line."""
    text = inspect.cleandoc(doc or "")
    return " ".join(text.split("\n\n", 1)[0].split())


def constructor_docs(cls: type) -> dict[str, str]:
    """The Args entries of the class and its constructor, bases first (a subclass's entry wins)."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if klass.__module__.startswith("qpik"):
            init = klass.__dict__.get("__init__")
            docs.update(arg_docs(klass.__doc__))
            docs.update(arg_docs(init.__doc__ if init is not None else None))
    return docs


def params_class(owner: object, params: list[inspect.Parameter]) -> type | None:
    """The dataclass a ``**params`` parameter is filled into: ``owner.Params``, or the class its docstring
    names (``**params: :class:`GPMParams` by name``) in the owner's module."""
    if not any(p.kind is p.VAR_KEYWORD for p in params):
        return None
    named = getattr(owner, "Params", None)
    if named is None:
        found = re.search(r"\*\*\w+: :class:`~?([\w.]+)`", inspect.getdoc(owner) or "")
        if found:
            named = getattr(sys.modules[owner.__module__], found.group(1).rsplit(".", 1)[-1], None)
    return named if dataclasses.is_dataclass(named) else None


def params_rows(cls: type, where: str, missing: list[str]) -> list[str]:
    """The fields of a parameters dataclass, as keyword parameters."""
    fields = parameters(cls, False)
    rows = table(fields, arg_docs(cls.__doc__), f"{where} ({cls.__name__})", missing)
    intro = f"Keyword parameters (`**params`: the fields of `{cls.__name__}`, by these names in `--set` too):"
    return [intro, "", *rows]


def own_methods(cls: type) -> list[tuple[str, object]]:
    """Public methods defined by ``cls`` itself (or by a qpik base it does not override) that take arguments."""
    out = []
    for name in sorted(vars(cls)):
        member = inspect.getattr_static(cls, name)
        if name.startswith("_"):
            continue
        function = member.__func__ if isinstance(member, (staticmethod, classmethod)) else member
        if inspect.isfunction(function) and parameters(function, not isinstance(member, staticmethod)):
            out.append((name, function, not isinstance(member, staticmethod)))
    return out


def reference() -> tuple[list[str], list[str]]:
    """(the section's lines, what is missing from the docstrings)."""
    lines, missing = [BEGIN, ""], []
    group = None
    for name, obj in public_objects():
        title = module_title(name.rsplit(".", 1)[0])
        if title != group:
            group = title
            lines += [f"### {title}", ""]
        short = name.rsplit(".", 1)[1]
        if inspect.isclass(obj):
            if dataclasses.is_dataclass(obj):
                params = parameters(obj, False)
                docs = arg_docs(obj.__doc__)
            else:
                params = parameters(obj.__init__, True) if "__init__" in vars(obj) else parameters(obj, False)
                docs = constructor_docs(obj)
            lines += [f"#### `{signature_text(short, params)}`", "", summary(obj.__doc__), ""]
            named = params_class(obj, params)
            own = [p for p in params if not (named and p.kind is p.VAR_KEYWORD)]
            if own:
                lines += [*table(own, docs, name, missing), ""]
            if named is not None:
                lines += [*params_rows(named, name, missing), ""]
            for method_name, function, bound in own_methods(obj):
                method_params = parameters(function, bound)
                lines += [f"`{short}.{signature_text(method_name, method_params)}`: {summary(function.__doc__)}", ""]
                lines += [*table(method_params, arg_docs(function.__doc__), f"{name}.{method_name}", missing), ""]
        else:
            params = parameters(obj, False)
            lines += [f"#### `{signature_text(short, params)}`", "", summary(obj.__doc__), ""]
            if params:
                lines += [*table(params, arg_docs(obj.__doc__), name, missing), ""]
    return [*lines, END], missing


def module_title(module: str) -> str:
    application = {m.rsplit(".", 1)[0] if m.count(".") > 1 else m for m, _ in APPLICATION}
    return "The application" if module in application else f"`{module}`"


def page_with(section: list[str]) -> str:
    text = PAGE.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{PAGE} lacks the reference markers {BEGIN!r} ... {END!r}")
    head, rest = text.split(BEGIN, 1)
    return head + "\n".join(section) + rest.split(END, 1)[1]


def main(argv: list[str]) -> int:
    section, missing = reference()
    new = page_with(section)
    if "--check" in argv:
        behind = (
            [] if new == PAGE.read_text() else ["docs/api.md's reference is behind: run python docs/api_reference.py"]
        )
        for line in missing + behind:
            print(line)
        return 1 if missing or behind else 0
    PAGE.write_text(new)
    for line in missing:
        print(line)
    return 1 if missing else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
