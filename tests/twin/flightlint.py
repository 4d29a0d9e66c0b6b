"""Lint for flight code (firmware/ and boards/pycubed/): reject CPython-only constructs and
any ulab name that CircuitPython 9.2/10 (ulab 6.5.3) does not ship.

Rules (each violation is reported as ``file:line: RULE message``):

* MATMUL      ``@`` / ``@=``                      (ulab has no __matmul__, issue #277)
* FSTR_EQ     f-string self-documenting ``{x=}``
* IMPORT      ``typing``, ``dataclasses``, ``enum``, ``abc``, ``numpy``, ``scipy`` imports, and any
              module that the pycubed_v05 CircuitPython build does not have (``itertools``,
              ``functools``, ``copy``, ``datetime``, ``logging``, ...: see ``CIRCUITPY_MODULES``);
              the flight code's own modules (firmware/, firmware/lib/, boards/pycubed/) are allowed
* STDLIB      ``os.<name>`` / ``time.<name>`` that CircuitPython's ``os`` / ``time`` lack
              (``os.path``, ``os.makedirs``, ``os.environ``, ``time.perf_counter``, ``time.time_ns``, ...)
* WALRUS      ``:=`` inside a comprehension
* MATCH       ``match`` statement
* ULAB        ``np.<name>`` / ``linalg.<name>`` / ``spy.<name>`` (and names imported from the
              ulab modules) not in the ulab 6.5.3 list (boards/twin/shim/ulab/_names.py)
* NDARRAY     ``.astype`` / ``.ndim`` attributes, argument-less ``.sum() .mean() .std() .max() .min()
              .any() .all() .argmax() .argmin()`` calls and ``.fill() .dot() .ravel() .squeeze() .item()
              .cumsum() .prod() .round() .clip()`` calls (none is an ndarray method in ulab 6.5.3)
* LISTINDEX   subscript with a list literal, ``a[[0, 2]]`` (ulab silently returns None)

Names are resolved through the file's imports (``from ulab import numpy as xp`` makes
``xp.`` checked; ``from adcs import linalg`` makes ``linalg.`` *not* a ulab module).  The
bare names ``np`` and ``spy`` are checked even when their import is not visible.
"""

import ast
import os
import re
import sys

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(REPO, "boards", "twin", "shim"))
try:
    from ulab import _names as N   # the shim's single source of truth (pure data module)
finally:
    sys.path.pop(0)

BANNED_IMPORTS = {"typing", "dataclasses", "enum", "abc", "numpy", "scipy"}
# Modules the stock pycubed_v05 build lacks but the pycubed_adcs image turns on
# (boards/pycubed/firmware/adcs_frozen.mk): allowed only inside ``try: ... except ImportError:``,
# so that the stock image still runs the code (adcs/sha256.py falls back to pure Python).
OPTIONAL_MODULES = {"hashlib"}

# module path -> allowed attribute names
MODULES = {
    "ulab": set(N.ULAB),
    "ulab.numpy": set(N.NUMPY),
    "ulab.numpy.linalg": set(N.NUMPY_LINALG),
    "ulab.numpy.fft": set(N.NUMPY_FFT),
    "ulab.scipy": set(N.SCIPY),
    "ulab.scipy.linalg": set(N.SCIPY_LINALG),
    "ulab.scipy.optimize": set(N.SCIPY_OPTIMIZE),
    "ulab.scipy.signal": set(N.SCIPY_SIGNAL),
    "ulab.scipy.special": set(N.SCIPY_SPECIAL),
    "ulab.utils": set(N.UTILS),
}
# Modules of the pycubed_v05 CircuitPython 9.2/10 build: the twin's list (boards/twin/shimpath.py),
# which `python -m boards.twin.run` enforces at run time too.
sys.path.insert(0, REPO)
try:
    from boards.twin.shimpath import CIRCUITPY_MODULES
finally:
    sys.path.pop(0)
# CircuitPython's os and time (shared-bindings/os, shared-bindings/time): nothing else exists there.
STDLIB_ATTRS = {
    "os": set("chdir getcwd getenv listdir mkdir remove rename rmdir sep stat statvfs sync uname unlink "
              "urandom utime".split()),
    "time": set("localtime mktime monotonic monotonic_ns sleep struct_time time".split()),
}
STDLIB_HINTS = {"path": "CircuitPython has no os.path: join with '/' and use os.stat",
                "perf_counter": "use time.monotonic_ns()", "time_ns": "use time.monotonic_ns() or the board's time_ns()",
                "makedirs": "use os.mkdir per level", "environ": "use os.getenv()"}
NDARRAY_NOARG_CALLS = ("sum", "mean", "std", "max", "min", "any", "all", "argmax", "argmin")
NDARRAY_CALLS = ("fill", "dot", "ravel", "squeeze", "item", "cumsum", "prod", "round", "clip")

DEFAULT_BINDINGS = {"np": "ulab.numpy", "spy": "ulab.scipy"}
FALLBACK_LINALG = "ulab.numpy.linalg"     # bare `linalg` when nothing else binds it

_FSTR_EQ = re.compile(r"(?<!\{)\{[^{}]*?[^=!<>{}\s]\s*=\s*(![rsa])?(:[^{}]*)?\}")


class _Linter(ast.NodeVisitor):
    def __init__(self, filename, source, local_modules=None):
        self.filename = filename
        self.source = source
        self.errors = []
        self.bind = {}          # local name -> ulab module path (or None: known non-ulab)
        self.std = {}           # local name -> "os" / "time" (bound by import)
        self.local = flight_modules() if local_modules is None else set(local_modules)
        self._comp = 0
        self._guarded = 0       # inside the body of a try whose handlers catch ImportError

    def _check_module(self, node, name):
        top = name.split(".")[0]
        if top in BANNED_IMPORTS or top in CIRCUITPY_MODULES or top in self.local:
            return
        if top in OPTIONAL_MODULES and self._guarded:
            return
        self.err(node, "IMPORT", "module %s does not exist on CircuitPython 9.2/10 (pycubed_v05)%s" % (
            name, "; guard it with try/except ImportError" if top in OPTIONAL_MODULES else ""))

    def visit_Try(self, node):
        def catches(h):
            t = h.type
            names = t.elts if isinstance(t, ast.Tuple) else [t]
            return any(isinstance(x, ast.Name) and x.id == "ImportError" for x in names)
        guarded = any(catches(h) for h in node.handlers if h.type is not None)
        self._guarded += guarded
        for n in node.body:
            self.visit(n)
        self._guarded -= guarded
        for n in node.handlers + node.orelse + node.finalbody:
            self.visit(n)

    def err(self, node, rule, msg):
        self.errors.append("%s:%d: %s %s" % (self.filename, getattr(node, "lineno", 0), rule, msg))

    # imports -------------------------------------------------------------------------
    def visit_Import(self, node):
        for a in node.names:
            top = a.name.split(".")[0]
            if top in BANNED_IMPORTS:
                self.err(node, "IMPORT", "import of %s (not available on CircuitPython)" % a.name)
            self._check_module(node, a.name)
            if a.name in STDLIB_ATTRS:
                self.std[a.asname or a.name] = a.name
            if a.name in MODULES:
                if a.asname:
                    self.bind[a.asname] = a.name
                else:
                    self.bind[top] = "ulab" if top == "ulab" else None
            elif a.name.startswith("ulab."):
                self.err(node, "ULAB", "no module %s in ulab 6.5.3" % a.name)
            else:
                self.bind[a.asname or top] = None

    def visit_ImportFrom(self, node):
        mod = node.module or ""
        top = mod.split(".")[0]
        if top in BANNED_IMPORTS and node.level == 0:
            self.err(node, "IMPORT", "import from %s (not available on CircuitPython)" % mod)
        if node.level == 0:
            self._check_module(node, mod)
        for a in node.names:
            local = a.asname or a.name
            if node.level == 0 and mod in STDLIB_ATTRS and a.name not in STDLIB_ATTRS[mod] and a.name != "*":
                self.err(node, "STDLIB", "%s.%s does not exist on CircuitPython (%s)"
                         % (mod, a.name, STDLIB_HINTS.get(a.name, "absent")))
            if node.level == 0 and mod in MODULES:
                full = mod + "." + a.name
                if a.name not in MODULES[mod]:
                    self.err(node, "ULAB", "%s is not in ulab 6.5.3 (%s)" % (full, N.HINTS.get(a.name, "absent")))
                self.bind[local] = full if full in MODULES else None
            elif node.level == 0 and mod.startswith("ulab"):
                self.err(node, "ULAB", "no module %s in ulab 6.5.3" % mod)
            else:
                self.bind[local] = None
        self.generic_visit(node)

    # attribute chains -------------------------------------------------------------
    def _module_of(self, name):
        if name in self.bind:
            return self.bind[name]
        if name in DEFAULT_BINDINGS:
            return DEFAULT_BINDINGS[name]
        if name == "linalg":
            return FALLBACK_LINALG
        return None

    def visit_Attribute(self, node):
        chain = []
        cur = node
        while isinstance(cur, ast.Attribute):
            chain.append(cur.attr)
            cur = cur.value
        if isinstance(cur, ast.Name) and cur.id in self.std and len(chain) >= 1:
            std = self.std[cur.id]
            attr = chain[-1]
            if attr not in STDLIB_ATTRS[std]:
                self.err(node, "STDLIB", "%s.%s does not exist on CircuitPython (%s)"
                         % (std, attr, STDLIB_HINTS.get(attr, "absent")))
            return
        if isinstance(cur, ast.Name):
            mod = self._module_of(cur.id)
            if mod is not None:
                for attr in reversed(chain):
                    allowed = MODULES.get(mod)
                    if allowed is None:
                        break
                    if attr not in allowed:
                        self.err(node, "ULAB", "%s.%s is not in ulab 6.5.3 (%s)"
                                 % (cur.id if mod == self._module_of(cur.id) else mod, attr,
                                    N.HINTS.get(attr, "absent on CircuitPython 9.2/10")))
                        break
                    mod = mod + "." + attr
                # do not descend: the chain has been checked
                return
        if node.attr in ("astype", "ndim"):
            self.err(node, "NDARRAY", ".%s does not exist on ulab arrays" % node.attr)
        self.generic_visit(node)

    def visit_Call(self, node):
        f = node.func
        if isinstance(f, ast.Attribute) and not self._is_module_ref(f.value):
            if f.attr in NDARRAY_NOARG_CALLS and not node.args and not node.keywords:
                self.err(node, "NDARRAY", ".%s() is not an ndarray method in ulab (use np.%s(a))" % (f.attr, f.attr))
            elif f.attr in NDARRAY_CALLS:
                self.err(node, "NDARRAY", ".%s() is not an ndarray method in ulab 6.5.3" % f.attr)
        self.generic_visit(node)

    def _is_module_ref(self, node):
        """True for ``np`` / ``np.linalg`` / ``os``...: a module, not an array."""
        while isinstance(node, ast.Attribute):
            node = node.value
        return isinstance(node, ast.Name) and (self._module_of(node.id) is not None or node.id in self.std
                                               or node.id in ("math", "random"))

    def visit_Subscript(self, node):
        sl = node.slice
        parts = sl.elts if isinstance(sl, ast.Tuple) else [sl]
        if any(isinstance(p, (ast.List, ast.ListComp)) for p in parts):
            self.err(node, "LISTINDEX", "list index: ulab silently returns None (assignment is ignored)")
        self.generic_visit(node)

    # syntax -------------------------------------------------------------------------
    def visit_BinOp(self, node):
        if isinstance(node.op, ast.MatMult):
            self.err(node, "MATMUL", "'@' does not exist in ulab (use np.dot)")
        self.generic_visit(node)

    def visit_AugAssign(self, node):
        if isinstance(node.op, ast.MatMult):
            self.err(node, "MATMUL", "'@=' does not exist in ulab (use np.dot)")
        self.generic_visit(node)

    def visit_JoinedStr(self, node):
        seg = ast.get_source_segment(self.source, node) or ""
        if _FSTR_EQ.search(seg.replace("{{", "").replace("}}", "")):
            self.err(node, "FSTR_EQ", "self-documenting f-string '{x=}' (CPython 3.8+ only)")
        self.generic_visit(node)

    def _visit_comp(self, node):
        self._comp += 1
        self.generic_visit(node)
        self._comp -= 1

    visit_ListComp = visit_SetComp = visit_DictComp = visit_GeneratorExp = _visit_comp

    def visit_NamedExpr(self, node):
        if self._comp:
            self.err(node, "WALRUS", "':=' inside a comprehension")
        self.generic_visit(node)

    def visit_Match(self, node):
        self.err(node, "MATCH", "'match' statement (not in MicroPython/CircuitPython)")
        self.generic_visit(node)


def lint_source(source, filename="<string>", local_modules=None):
    """Return the list of violations (strings) in ``source``.  ``local_modules``: top-level
    names that are flight-code modules (default: :func:`flight_modules`)."""
    try:
        tree = ast.parse(source, filename)
    except SyntaxError as e:
        return ["%s:%s: SYNTAX %s" % (filename, e.lineno, e.msg)]
    # two passes so that imports anywhere in the file bind names before use-checks
    lin = _Linter(filename, source, local_modules)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            lin.visit(node)
    lin.errors = []
    lin.visit(tree)
    return lin.errors


def lint_file(path):
    with open(path, encoding="utf-8") as f:
        return lint_source(f.read(), os.path.relpath(path, REPO))


def flight_modules():
    """Top-level module names the flight code provides itself: packages and modules in
    firmware/lib/, firmware/*.py, and boards/<target>/*.py (each target's adcs_board and drivers
    are copied to CIRCUITPY/lib)."""
    names = set()
    dirs = [os.path.join(REPO, "firmware", "lib"), os.path.join(REPO, "firmware")]
    boards = os.path.join(REPO, "boards")
    if os.path.isdir(boards):
        dirs += [os.path.join(boards, d) for d in sorted(os.listdir(boards))
                 if d not in ("twin", "__pycache__") and os.path.isdir(os.path.join(boards, d))]
    for d in dirs:
        if not os.path.isdir(d):
            continue
        for fn in os.listdir(d):
            full = os.path.join(d, fn)
            if fn.endswith(".py"):
                names.add(fn[:-3])
            elif os.path.isdir(full) and os.path.exists(os.path.join(full, "__init__.py")):
                names.add(fn)
    names.add("adcs_main")      # firmware/code.py as frozen into the pycubed_adcs firmware (ground/firmware_stage.py)
    return names


def flight_files():
    """Every .py under firmware/ and boards/pycubed/ (sorted, repo-relative)."""
    out = []
    for top in ("firmware", os.path.join("boards", "pycubed")):
        for dirpath, dirnames, filenames in os.walk(os.path.join(REPO, top)):
            dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
            for fn in sorted(filenames):
                if fn.endswith(".py"):
                    out.append(os.path.relpath(os.path.join(dirpath, fn), REPO))
    return out
