"""Sphinx configuration of the API reference: the public face and every module's docstrings, references checked.

Build (warnings are errors, every unresolved cross-reference is one)::

    .venv/bin/python -m sphinx -n -W --keep-going -b html docs/api "$(mktemp -d)"

``tests/test_docs_build.py`` runs the same build. The pages are written at
the start of every build into ``_modules/`` beside this file (git-ignored):
one page per package with its public names (its ``__all__``, documented
under the names users import them by) and one page per module of the four
packages with what the module defines, found by walking the packages, so a
module added or removed needs no edit here.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import shutil
from pathlib import Path
from types import ModuleType

project = "shieldgame"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]
nitpicky = True
autodoc_member_order = "bysource"
# A method without a docstring of its own shows none: the one it would inherit is
# often a third-party base's (gymnasium.Env.render), written for another reference.
autodoc_inherit_docstrings = False
# Signatures' hints show as written (``np.ndarray``, ``Arena``) instead of as
# references: a hint names a type, and a type's import path is not its
# documented name (numpy's ``np``, names imported under TYPE_CHECKING).
autodoc_typehints = "none"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
# "Attributes:" sections as fields of their class, not as attribute entries of
# their own (a NamedTuple's fields are documented once, by autodoc).
napoleon_use_ivar = True
# Types written in Google sections ("x (optional int): ...", "Returns: bool:")
# are prose, not references: they render as text. The references this build
# checks are the roles (:class:, :func:, :mod:, :data:, :meth:, :attr:).
napoleon_use_param = False
napoleon_use_rtype = False
napoleon_use_keyword = False
html_theme = "basic"
# The docstrings are written to be read as plain text too: some hold Markdown
# tables and formulas that docutils cannot parse as reStructuredText. This
# build checks the references, so docutils' markup messages are not errors
# (an unresolved role is a Sphinx warning, still an error under -W).
suppress_warnings = ["docutils"]

# Targets outside this project. Without network access (no intersphinx
# inventory can be fetched), references to Python's, numpy's, Gymnasium's,
# PettingZoo's and the other third-party libraries' objects cannot resolve;
# they are ignored here by their package prefix. Nothing of shieldgame's own
# is ignored: every reference to a shieldgame name must resolve.
_EXTERNAL = (
    "numpy",
    "np",
    "numba",
    "gymnasium",
    "gym",
    "pettingzoo",
    "torch",
    "stormpy",
    "stable_baselines3",
    "sb3_contrib",
    "tianshou",
    "minigrid",
    "ray",
    "supersuit",
    "lark",
    "matplotlib",
    "tqdm",
    "PIL",
    # Python's standard library
    "collections",
    "concurrent",
    "typing",
    "abc",
    "enum",
    "dataclasses",
    "pathlib",
    "types",
    "argparse",
    "multiprocessing",
    "random",
    "io",
    "os",
    "json",
    "tomllib",
    "functools",
    "itertools",
    "contextlib",
    "warnings",
)
nitpick_ignore_regex = [(r"py:.*", rf"({'|'.join(_EXTERNAL)})(\..*)?")]

# Undocumented members are listed too: a reference checks that its target
# exists (a method that implements a protocol may have no docstring of its own).
_OPTIONS = "   :undoc-members:\n   :show-inheritance:\n"

#: the packages whose ``__all__`` is the public face
_FACES = ("shieldgame", "shieldgame.agents", "shieldgame.arenas")
_PACKAGES = (*_FACES, "shieldgame.scripts")


def _modules(package: str) -> list[str]:
    """``package``'s public modules, depth first (private ``_x`` modules are left out)."""
    root = importlib.import_module(package)
    return [
        info.name
        for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}.")
        if not any(part.startswith("_") for part in info.name.split("."))
    ]


def _title(name: str) -> str:
    title = f"``{name}``"
    return f"{title}\n{'=' * len(title)}\n\n"


def _face_page(package: str, modules: set[str]) -> str:
    """The package's docstring, then each public name documented as ``package.name`` (its home is its canonical name).

    A public name that is also a submodule's name is shown but not indexed
    here: the module keeps the name, and the object is documented in its module.
    """
    module = importlib.import_module(package)
    lines = [_title(package), f".. automodule:: {package}\n\n", "Public names\n------------\n\n"]
    for name in module.__all__:
        kind = _kind(getattr(module, name))
        lines.append(f".. auto{kind}:: {package}.{name}\n" + ("   :members:\n" + _OPTIONS if kind == "class" else ""))
        if f"{package}.{name}" in modules:
            lines.append("   :no-index:\n")
        lines.append("\n")
    return "".join(lines)


def _kind(value: object) -> str:
    return "class" if inspect.isclass(value) else "function" if callable(value) else "data"


def _defined(module: ModuleType) -> list[str]:
    """The public names ``module``'s own source defines at its top level (not those it imports), in order."""
    names: list[str] = []
    for node in ast.parse(inspect.getsource(module)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.append(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names += [n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)]
    return [n for n in dict.fromkeys(names) if not n.startswith("_")]


def _module_page(name: str) -> str:
    """What the module defines (a public name is documented here too, as the canonical name of its face's entry)."""
    members = _defined(importlib.import_module(name))
    listed = f"   :members: {', '.join(members)}\n{_OPTIONS}" if members else ""
    return _title(name) + f".. automodule:: {name}\n{listed}"


def _write_pages(app) -> None:
    """One page per package face and per module under ``_modules/``, and the toctree that lists them."""
    if not app.config.api_pages:
        return
    here = Path(app.srcdir)
    pages = here / "_modules"
    shutil.rmtree(pages, ignore_errors=True)
    pages.mkdir()
    modules = sorted({name for package in _PACKAGES for name in _modules(package)} - set(_PACKAGES))
    for package in _FACES:
        (pages / f"{package}.rst").write_text(_face_page(package, set(modules)))
    (pages / "shieldgame.scripts.rst").write_text(_title("shieldgame.scripts") + ".. automodule:: shieldgame.scripts\n")
    for name in modules:
        (pages / f"{name}.rst").write_text(_module_page(name))
    listing = "\n".join(f"   _modules/{name}" for name in [*_PACKAGES, *modules])
    (here / "_modules.rst.inc").write_text(f".. toctree::\n   :maxdepth: 1\n\n{listing}\n")


def _prose_types(app, what, name, obj, options, lines: list[str]) -> None:
    """Render napoleon's ``:type:`` / ``:vartype x:`` fields (prose such as "Boolean (S, A)") as text."""
    for i, line in enumerate(lines):
        for field in (":type:", ":vartype "):
            if line.startswith(field):
                head, _, text = line.partition(": ") if field == ":type:" else line[1:].partition(": ")
                label = "Type" if field == ":type:" else f"Type of {head.split()[1]}"
                lines[i] = f":{label}: {text.strip()}"


def _joined_names(app, what, name, obj, options, lines: list[str]) -> None:
    """``:ivar a, b: text`` (one entry for several attributes) as one name, not as a type ``a,`` and a name ``b``."""
    for i, line in enumerate(lines):
        if line.startswith(":ivar ") and ", " in line.partition(": ")[0]:
            head, sep, text = line.partition(": ")
            lines[i] = head.replace(", ", ",") + sep + text


def _public_bases(app, name, obj, options, bases: list) -> None:
    """Private base classes (``_Base``) are not documented: the shown bases are the public ones."""
    bases[:] = [base for base in bases if not getattr(base, "__name__", "").startswith("_")]


def setup(app) -> None:
    """Write the pages before the sources are read (unless ``api_pages`` is off); napoleon's type fields as text."""
    # -D api_pages=0 builds the sources as they are (a test's own page), without the generated ones
    app.add_config_value("api_pages", True, "env", bool)
    app.connect("builder-inited", _write_pages)
    app.connect("autodoc-process-docstring", _prose_types, priority=600)
    app.connect("autodoc-process-docstring", _joined_names, priority=600)
    app.connect("autodoc-process-bases", _public_bases)
