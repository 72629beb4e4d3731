"""The package's layering: a subpackage imports only the ones below it, and no two modules import
each other (read from the source with `ast`, lazy imports inside functions included)."""
import ast
import os

import pytest

ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "mjx_quad")
# bottom to top; "" is the package's own top level (config, config_json, xla_options)
LAYERS = ("", "sim", "agent", "deploy", "evaluate", "detect", "train")


def _modules():  # name -> path
  for dirpath, _, files in os.walk(ROOT):
    for f in files:
      if f.endswith(".py"):
        path = os.path.join(dirpath, f)
        rel = os.path.relpath(path, os.path.dirname(ROOT))[:-3].replace(os.sep, ".")
        yield rel.removesuffix(".__init__"), path


MODULES = {}


def _imports(path):
  """The modules of ours that `path` imports: `from mjx_quad.a import b` is mjx_quad.a.b where that
  is a module, else mjx_quad.a."""
  out = set()
  for node in ast.walk(ast.parse(open(path).read())):
    if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mjx_quad"):
      for a in node.names:
        sub = f"{node.module}.{a.name}"
        out.add(sub if sub in MODULES else node.module)
    elif isinstance(node, ast.Import):
      out.update(a.name for a in node.names if a.name.startswith("mjx_quad"))
  return out




MODULES.update(_modules())


def layer(module: str) -> str:
  parts = module.split(".")
  return parts[1] if len(parts) > 1 and parts[1] in LAYERS else ""


def test_every_subpackage_is_a_layer():
  pkgs = {d for d in os.listdir(ROOT) if os.path.isfile(os.path.join(ROOT, d, "__init__.py"))}
  assert pkgs == set(LAYERS) - {""}


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m != "mjx_quad"))
def test_no_import_runs_back_up(module):
  mine = LAYERS.index(layer(module))
  for imp in _imports(MODULES[module]):
    theirs = LAYERS.index(layer(imp))
    assert theirs <= mine, f"{module} ({LAYERS[mine] or 'top'}) imports {imp} ({LAYERS[theirs]}) from above"


def test_no_circle():
  graph = {m: _imports(p) - {m} for m, p in MODULES.items()}
  for m in graph:
    seen, stack = set(), list(graph[m])
    while stack:
      n = stack.pop()
      assert n != m, f"{m} imports itself back through {sorted(seen)}"
      if n not in seen:
        seen.add(n)
        stack.extend(graph.get(n, ()))
