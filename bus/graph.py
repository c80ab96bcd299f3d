"""The graph file: loading (safe YAML, with line numbers), checking, and resolving endpoints.

A graph is a list of nodes; each has an `id`, a `type` (a registered node type name, see below),
`params`,
`inputs` written dora's way (`name: node/output`, or `name: {source: node/output, mode:
reliable|latest, queue: N, max_lag_s: S}`; max_lag_s: while the capture runs, a live stage skips a
message more than S seconds behind the newest one waiting, see bus.node) and `outputs` naming
each output's message type. The topic of an
output is `<node id>/<output name>`. A node may say `nice: N` (its process at a lower CPU priority,
0..19) and `process: NAME` (the nodes of one name share one process, their messages to one another
handed over in it: bus.container). `check_graph` finds unknown node types and parameters,
dangling inputs, type mismatches across an edge, cycles and a process grouping that cannot work
(check_processes), without starting anything, and names
the file and line of each problem.

Node types: the runtime knows none by name. A type name is looked up in the registries that
installed packages declare in the entry-point group ``mocap_curves.node_types`` (each entry a
mapping of type name -> ``"module:Class"``; this project's is ``nodes:NODE_TYPES``, declared in
pyproject.toml), or in a mapping the caller hands in (``types=``, kept on the Graph), then among
the runtime's own types (relay, recorder); ``package.module:Class`` names a class directly.
Classes are imported only when a graph uses them, and a node process is given its class path by
the supervisor (``"class"`` in its spec), so it looks nothing up.
"""
from __future__ import annotations

import functools
import importlib
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

import yaml

from msgs import MESSAGE_TYPES

from .params import ParamError
from .transport import LATEST, RELIABLE

ID_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
TOP_KEYS = {"name", "description", "transport", "bind", "keys", "base_port", "nodes", "each"}
PLACEHOLDER_RE = re.compile(r"\{([A-Za-z_]\w*)\}")
NODE_KEYS = {"id", "type", "params", "inputs", "outputs", "host", "port", "respawn", "description", "nice",
             "process"}
# `nice:` a node's process runs at this much lower CPU priority (os.nice; 0 the default, 19 the least):
# a long-running stage (a detector) niced lets the short ones preempt it instead of queueing behind it.
MAX_NICE = 19
INPUT_KEYS = {"source", "mode", "queue", "max_lag_s"}


# Node types the runtime itself provides (beside the registered ones).
BUS_NODE_TYPES = {"relay": "bus.relay:Relay", "recorder": "bus.record:Recorder"}
TYPE_PATH_RE = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")
NODE_TYPES_GROUP = "mocap_curves.node_types"


@functools.cache
def registered_node_types() -> dict:
    """type name -> "module:Class" from every registry in the entry-point group NODE_TYPES_GROUP
    (registries in entry-point name order; the first to name a type wins)."""
    types: dict = {}
    for ep in sorted(entry_points(group=NODE_TYPES_GROUP), key=lambda e: e.name):
        registry = ep.load()
        if not isinstance(registry, Mapping):
            raise TypeError(f"entry point {ep.name} = {ep.value} (group {NODE_TYPES_GROUP}) is a "
                            f"{type(registry).__name__}, not a mapping of node type names to 'module:Class'")
        for name, target in registry.items():
            types.setdefault(name, target)
    return types


def node_target(type_name: str, types: Mapping | None = None) -> str:
    """The ``"module:Class"`` of a graph's `type:` (see the module docstring); KeyError naming the
    known types when there is none."""
    known = registered_node_types() if types is None else types
    target = known.get(type_name) or BUS_NODE_TYPES.get(type_name)
    if target is None and isinstance(type_name, str) and TYPE_PATH_RE.match(type_name):
        target = type_name
    if target is None:
        hint = "" if known else (f"; no node types are registered (entry-point group {NODE_TYPES_GROUP}: "
                                 f"is the project installed? pip install -e .)")
        raise KeyError(f"unknown node type {type_name!r} (known: {sorted(set(known) | set(BUS_NODE_TYPES))}, "
                       f"or package.module:Class){hint}")
    return target


def node_class(type_name: str, types: Mapping | None = None):
    """The class of a graph's `type:` (``types``: a registry handed in instead of the registered
    ones). KeyError naming the known types when there is none; ImportError when its module is broken."""
    return load_node_class(node_target(type_name, types), type_name)


def load_node_class(target: str, type_name: str = ""):
    """The class a ``"module:Class"`` names (what a node process gets in its spec: no registry is
    read); KeyError when the module has no such class."""
    module, _, cls_name = target.partition(":")
    cls = getattr(importlib.import_module(module), cls_name, None)
    if cls is None:
        raise KeyError(f"node type {type_name or target!r}: module {module} has no class {cls_name}")
    return cls


class GraphError(ValueError):
    """One or more problems in a graph file, each naming file and line."""

    def __init__(self, problems: list[str]):
        self.problems = problems
        super().__init__("\n".join(problems))


@dataclass
class InputSpec:
    name: str
    source_node: str
    source_output: str
    mode: str = RELIABLE
    queue: int = 2
    line: int = 0
    max_lag_s: float | None = None

    @property
    def topic(self) -> str:
        return f"{self.source_node}/{self.source_output}"


@dataclass
class NodeSpec:
    id: str
    type: str
    params: dict = field(default_factory=dict)
    inputs: dict = field(default_factory=dict)     # name -> InputSpec
    outputs: dict = field(default_factory=dict)    # name -> message type name
    host: str | None = None
    port: int | None = None
    respawn: bool = True
    line: int = 0
    param_lines: dict = field(default_factory=dict)
    type_line: int = 0
    nice: int = 0
    process: str | None = None     # the process group it shares with other nodes (bus.container)
    process_line: int = 0


@dataclass
class Graph:
    path: str
    name: str
    nodes: dict            # id -> NodeSpec (file order)
    transport: str = "ipc"
    bind: str = "127.0.0.1"
    keys: str | None = None
    base_port: int = 27500
    types: Mapping | None = None   # node type registry handed in by the caller; None: the registered ones
    each: dict = field(default_factory=dict)   # placeholder -> the node whose stream_names it stands for
    each_line: int = 0

    def consumers(self, node_id: str, output: str) -> list[tuple[str, InputSpec]]:
        return [(n.id, i) for n in self.nodes.values() for i in n.inputs.values()
                if i.source_node == node_id and i.source_output == output]

    def topological_order(self) -> list[str]:
        order, seen = [], set()

        def visit(nid):
            if nid in seen:
                return
            seen.add(nid)
            for i in self.nodes[nid].inputs.values():
                if i.source_node in self.nodes:
                    visit(i.source_node)
            order.append(nid)

        for nid in self.nodes:
            visit(nid)
        return order

    def sources(self) -> list[str]:
        return [n.id for n in self.nodes.values() if not n.inputs]

    def processes(self) -> dict:
        """{process name: [node ids, file order]} of the nodes a graph puts in one process (`process:`)."""
        out: dict = {}
        for n in self.nodes.values():
            if n.process:
                out.setdefault(n.process, []).append(n.id)
        return out

    def same_process(self, a: str, b: str) -> bool:
        na, nb = self.nodes.get(a), self.nodes.get(b)
        return bool(na and nb and na.process and na.process == nb.process)


def _lines(node: yaml.Node) -> Any:
    """Mirror of the composed YAML tree holding the 1-based line of every value."""
    if isinstance(node, yaml.MappingNode):
        return {"__line__": node.start_mark.line + 1,
                **{k.value: (_lines(v), k.start_mark.line + 1) for k, v in node.value if isinstance(k, yaml.ScalarNode)}}
    if isinstance(node, yaml.SequenceNode):
        return {"__line__": node.start_mark.line + 1, "__items__": [_lines(v) for v in node.value]}
    return {"__line__": node.start_mark.line + 1}


def _duplicate_keys(node: yaml.Node, path: str, out: list):
    if isinstance(node, yaml.MappingNode):
        seen = {}
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode):
                if k.value in seen:
                    out.append(f"{path}:{k.start_mark.line + 1}: duplicate key {k.value!r} "
                               f"(first at line {seen[k.value]})")
                seen[k.value] = k.start_mark.line + 1
            _duplicate_keys(v, path, out)
    elif isinstance(node, yaml.SequenceNode):
        for v in node.value:
            _duplicate_keys(v, path, out)


def parse_graph(text: str, path: str = "<graph>") -> tuple[Graph, list[str]]:
    """Parse graph text into a Graph and the list of structural problems found on the way."""
    try:
        data = yaml.safe_load(text)
        tree = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark else path
        raise GraphError([f"{where}: not valid YAML: {getattr(e, 'problem', None) or e}"]) from None
    problems: list[str] = []
    if not isinstance(data, dict):
        raise GraphError([f"{path}:1: a graph is a mapping with a 'nodes' list"])
    _duplicate_keys(tree, path, problems)
    lines = _lines(tree)
    top_line = lambda k: lines.get(k, ({}, 1))[1]  # noqa: E731
    for k in sorted(set(data) - TOP_KEYS):
        problems.append(f"{path}:{top_line(k)}: unknown top-level key {k!r} (known: {sorted(TOP_KEYS)})")
    transport = data.get("transport", "ipc")
    if transport not in ("ipc", "tcp"):
        problems.append(f"{path}:{top_line('transport')}: transport must be ipc or tcp, got {transport!r}")
    g = Graph(path=path, name=str(data.get("name", Path(path).stem)), nodes={}, transport=transport,
              bind=str(data.get("bind", "127.0.0.1")), keys=data.get("keys"),
              base_port=int(data.get("base_port", 27500)) if isinstance(data.get("base_port", 0), int) else 27500)
    each = data.get("each") or {}
    if not isinstance(each, dict) or not all(isinstance(k, str) and ID_RE.match(k) and isinstance(v, str)
                                             for k, v in each.items()):
        problems.append(f"{path}:{top_line('each')}: each must map a placeholder name to a node id "
                        f"(camera: capture), got {each!r}")
        each = {}
    g.each, g.each_line = dict(each), top_line("each")
    nodes = data.get("nodes")
    if not isinstance(nodes, list) or not nodes:
        raise GraphError(problems + [f"{path}:{top_line('nodes')}: 'nodes' must be a non-empty list"])
    node_lines = lines["nodes"][0].get("__items__", [])
    for idx, nd in enumerate(nodes):
        nl = node_lines[idx] if idx < len(node_lines) else {"__line__": 0}
        line = nl["__line__"]
        at = lambda k, nl=nl, line=line: nl.get(k, ({}, line))[1] if isinstance(nl, dict) else line  # noqa: E731
        if not isinstance(nd, dict):
            problems.append(f"{path}:{line}: node {idx} is not a mapping")
            continue
        for k in sorted(set(nd) - NODE_KEYS):
            problems.append(f"{path}:{at(k)}: node {nd.get('id', idx)!r}: unknown key {k!r} (known: {sorted(NODE_KEYS)})")
        nid = nd.get("id")
        if not isinstance(nid, str) or not ID_RE.match(PLACEHOLDER_RE.sub("x", nid)):
            problems.append(f"{path}:{at('id')}: node {idx}: 'id' must be a name like capture_1, got {nid!r}")
            continue
        if nid in g.nodes:
            problems.append(f"{path}:{at('id')}: duplicate node id {nid!r} (first at line {g.nodes[nid].line})")
            continue
        params = nd.get("params") or {}
        if not isinstance(params, dict):
            problems.append(f"{path}:{at('params')}: node {nid!r}: params must be a mapping")
            params = {}
        spec = NodeSpec(id=nid, type=str(nd.get("type", "")), params=dict(params), line=line,
                        host=nd.get("host"), port=nd.get("port"), respawn=bool(nd.get("respawn", True)),
                        type_line=at("type"))
        nice = nd.get("nice", 0)
        if isinstance(nice, bool) or not isinstance(nice, int) or not 0 <= nice <= MAX_NICE:
            problems.append(f"{path}:{at('nice')}: node {nid!r}: nice must be a whole number 0..{MAX_NICE} "
                            f"(a lower CPU priority; 0 the default), got {nice!r}")
            nice = 0
        spec.nice = nice
        proc = nd.get("process")
        if proc is not None and (not isinstance(proc, str) or not ID_RE.match(proc)):
            problems.append(f"{path}:{at('process')}: node {nid!r}: process must be a name like stages "
                            f"(the nodes of one name share a process), got {proc!r}")
            proc = None
        spec.process, spec.process_line = proc, at("process")
        pl = nl.get("params", ({}, line))[0] if isinstance(nl, dict) else {}
        spec.param_lines = {k: v[1] for k, v in pl.items() if k != "__line__"} if isinstance(pl, dict) else {}
        if "type" not in nd:
            problems.append(f"{path}:{line}: node {nid!r}: missing 'type'")
        ins = nd.get("inputs") or {}
        il = nl.get("inputs", ({}, line))[0] if isinstance(nl, dict) else {}
        if not isinstance(ins, dict):
            problems.append(f"{path}:{at('inputs')}: node {nid!r}: inputs must be a mapping name: node/output")
            ins = {}
        for name, src in ins.items():
            iline = il.get(name, ({}, line))[1] if isinstance(il, dict) else line
            mode, queue, max_lag = RELIABLE, 2, None
            if isinstance(src, dict):
                for k in sorted(set(src) - INPUT_KEYS):
                    problems.append(f"{path}:{iline}: node {nid!r} input {name!r}: unknown key {k!r}")
                mode, queue, max_lag = src.get("mode", RELIABLE), src.get("queue", 2), src.get("max_lag_s")
                src = src.get("source")
            if not isinstance(src, str) or src.count("/") != 1 or not all(src.split("/")) \
                    or not ID_RE.match(PLACEHOLDER_RE.sub("x", src.split("/")[0])):
                problems.append(f"{path}:{iline}: node {nid!r} input {name!r}: source must be 'node/output', got {src!r}")
                continue
            if mode not in (RELIABLE, LATEST):
                problems.append(f"{path}:{iline}: node {nid!r} input {name!r}: mode must be reliable or latest, got {mode!r}")
            if isinstance(queue, bool) or not isinstance(queue, int) or queue < 1:
                problems.append(f"{path}:{iline}: node {nid!r} input {name!r}: queue must be a positive integer")
                queue = 2
            if max_lag is not None and (isinstance(max_lag, bool) or not isinstance(max_lag, (int, float))
                                        or not max_lag > 0):
                problems.append(f"{path}:{iline}: node {nid!r} input {name!r}: max_lag_s must be a positive "
                                f"number of seconds, got {max_lag!r}")
                max_lag = None
            sn, so = src.split("/")
            spec.inputs[name] = InputSpec(name, sn, so, mode, queue, iline,
                                          None if max_lag is None else float(max_lag))
        outs = nd.get("outputs") or {}
        if not isinstance(outs, dict):
            problems.append(f"{path}:{at('outputs')}: node {nid!r}: outputs must be a mapping name: MessageType")
            outs = {}
        for name, tname in outs.items():
            if tname not in MESSAGE_TYPES:
                problems.append(f"{path}:{at('outputs')}: node {nid!r} output {name!r}: unknown message type "
                                f"{tname!r} (known: {sorted(MESSAGE_TYPES)})")
            spec.outputs[name] = tname
        g.nodes[nid] = spec
    return g, problems


def load_graph(path: str | Path, overrides: list[str] = (), check: bool = True,
               types: Mapping | None = None, composed: bool = False) -> Graph:
    """Read, apply `--set node.param=value` overrides and check a graph; raises GraphError.

    ``types``: a node type registry (name -> "module:Class") instead of the registered ones.
    ``composed``: its stages in one process (`compose`, launch.py --compose)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise GraphError([f"{p}: cannot read the graph file ({e.strerror})"]) from None
    g, problems = parse_graph(text, str(p))
    g.types = types
    # `--set` of a node written in the file first (a source's streams decide the expansion), then
    # of the nodes the expansion made (pose_cam3.min_visibility=...)
    early = [ov for ov in overrides if ov.partition(".")[0] in g.nodes]
    problems += apply_overrides(g, early)
    problems += expand_each(g)
    problems += apply_overrides(g, [ov for ov in overrides if ov not in early])
    if composed and not problems:
        compose(g)
    if check:
        problems += check_graph(g)
    if problems:
        raise GraphError(problems)
    return g


def _substituted(value, name: str, stream: str):
    """`value` with {name} replaced by `stream` in every string (lists and mappings walked)."""
    if isinstance(value, str):
        return value.replace("{" + name + "}", stream)
    if isinstance(value, list):
        return [_substituted(v, name, stream) for v in value]
    if isinstance(value, dict):
        return {_substituted(k, name, stream): _substituted(v, name, stream) for k, v in value.items()}
    return value


def _expanded_names(mapping: dict, name: str, streams, rename) -> dict:
    """A node's inputs or outputs with each entry whose name holds {name} copied per stream."""
    out = {}
    for k, v in mapping.items():
        if "{" + name + "}" in k:
            for s in streams:
                out[_substituted(k, name, s)] = rename(v, s)
        else:
            out[k] = v
    return out


def expand_each(g: Graph) -> list[str]:
    """The graph's `each:` placeholders expanded (after the `--set` of the nodes in the file).

    `each: {camera: capture}`: {camera} stands for each of node capture's streams, as its type says
    for its parameters (the class method `stream_names(spec)`: e.g. stereo_capture's cameras, one
    per video). A node whose id holds {camera} is one node per stream ({camera} replaced in its
    id, parameters, inputs and outputs); an input or output of any node whose name holds {camera}
    is one per stream (its source's {camera} replaced alike). So one graph file serves 2..N
    cameras, and `--check` checks the expanded graph."""
    problems: list[str] = []
    for name, source in g.each.items():
        src = g.nodes.get(source)
        if src is None:
            problems.append(f"{g.path}:{g.each_line}: each: {name}: no node {source!r} (nodes: {list(g.nodes)})")
            continue
        try:
            cls = node_class(src.type, g.types)
        except Exception as e:
            problems.append(f"{g.path}:{g.each_line}: each: {name}: node {source!r}: {e}")
            continue
        namer = getattr(cls, "stream_names", None)
        if namer is None:
            problems.append(f"{g.path}:{g.each_line}: each: {name}: node {source!r} ({src.type}) names no streams")
            continue
        try:
            streams = list(namer(src))
        except ValueError as e:
            problems.append(f"{g.path}:{src.line}: node {source!r}: {e}")
            continue
        bad = [s for s in streams if not ID_RE.match(s)]
        if bad:
            problems.append(f"{g.path}:{src.line}: node {source!r}: stream names must be names like cam1, got {bad}")
            continue
        nodes: dict = {}
        token = "{" + name + "}"
        for nid, n in g.nodes.items():
            copies = [(s, _substituted(nid, name, s)) for s in streams] if token in nid else [(None, nid)]
            for stream, cid in copies:
                if cid in nodes:
                    problems.append(f"{g.path}:{n.line}: each: node id {cid!r} made twice")
                    continue
                c = n if stream is None else replace(
                    n, id=cid, params=_substituted(n.params, name, stream),
                    inputs={_substituted(k, name, stream): replace(i, name=_substituted(i.name, name, stream),
                                                                   source_node=_substituted(i.source_node, name, stream),
                                                                   source_output=_substituted(i.source_output, name, stream))
                            for k, i in n.inputs.items()},
                    outputs={_substituted(k, name, stream): v for k, v in n.outputs.items()})
                c.inputs = _expanded_names(c.inputs, name, streams, lambda i, s: replace(
                    i, name=_substituted(i.name, name, s), source_node=_substituted(i.source_node, name, s),
                    source_output=_substituted(i.source_output, name, s)))
                c.outputs = _expanded_names(c.outputs, name, streams, lambda v, s: v)
                nodes[cid] = c
        g.nodes = nodes
    for n in g.nodes.values():
        left = {m for text in (n.id, *n.inputs, *(i.topic for i in n.inputs.values()), *n.outputs)
                for m in PLACEHOLDER_RE.findall(text)}
        if left:
            problems.append(f"{g.path}:{n.line}: node {n.id!r}: placeholder(s) {sorted(left)} not in the graph's "
                            f"each: {sorted(g.each)}")
    return problems


def apply_overrides(g: Graph, overrides) -> list[str]:
    from .params import parse_value

    problems = []
    for ov in overrides:
        key, eq, value = ov.partition("=")
        nid, dot, pname = key.partition(".")
        if not eq or not dot or not pname:
            problems.append(f"--set {ov!r}: expected node.param=value")
        elif nid not in g.nodes:
            problems.append(f"--set {ov!r}: no node {nid!r} in {g.path} (nodes: {list(g.nodes)})")
        else:
            g.nodes[nid].params[pname] = parse_value(value)
    return problems


def check_graph(g: Graph) -> list[str]:
    """Every problem the graph has before anything is started."""
    problems: list[str] = []
    classes = {}
    for n in g.nodes.values():
        tline = n.type_line or n.line
        try:
            cls = classes[n.id] = node_class(n.type, g.types)
        except KeyError as e:
            problems.append(f"{g.path}:{tline}: node {n.id!r}: {e.args[0]}")
            continue
        except Exception as e:  # registered, but its module does not import (not written yet, broken)
            problems.append(f"{g.path}:{tline}: node {n.id!r}: node type {n.type!r} cannot be loaded: "
                            f"{type(e).__name__}: {e}")
            continue
        unknown = sorted(set(n.params) - set(cls.params))
        if unknown:  # named at the line of the first unknown one
            first = min((n.param_lines.get(u, n.line) for u in unknown))
            problems.append(f"{g.path}:{first}: node {n.id!r}: unknown parameter(s) {unknown}; "
                            f"known: {sorted(cls.params)}")
        for pname, value in n.params.items():
            if pname in cls.params:
                try:
                    cls.params[pname].coerce(value, f"{g.path}:{n.param_lines.get(pname, n.line)}: node {n.id!r}: "
                                                    f"parameter {pname}")
                except ParamError as e:
                    problems.append(str(e))
        declared_out = cls.output_types(n)
        for oname, tname in n.outputs.items():
            if oname not in declared_out:
                problems.append(f"{g.path}:{n.line}: node {n.id!r} ({n.type}) has no output {oname!r} "
                                f"(outputs: {sorted(declared_out)})")
            elif declared_out[oname] and declared_out[oname].TYPE != tname:
                problems.append(f"{g.path}:{n.line}: node {n.id!r} output {oname!r} is {declared_out[oname].TYPE}, "
                                f"the graph says {tname}")
        declared_in = cls.input_types(n)
        for iname, spec in n.inputs.items():
            if iname not in declared_in:
                problems.append(f"{g.path}:{spec.line}: node {n.id!r} ({n.type}) has no input {iname!r} "
                                f"(inputs: {sorted(declared_in)})")
        for iname, (itype, required) in declared_in.items():
            if required and iname not in n.inputs:
                problems.append(f"{g.path}:{n.line}: node {n.id!r} ({n.type}): required input {iname!r} is not connected")
    for n in g.nodes.values():
        for spec in n.inputs.values():
            edge = f"edge {spec.topic} -> {n.id}.{spec.name}"
            src = g.nodes.get(spec.source_node)
            if src is None:
                problems.append(f"{g.path}:{spec.line}: {edge}: dangling input, no node {spec.source_node!r}")
                continue
            if spec.source_output not in src.outputs:
                problems.append(f"{g.path}:{spec.line}: {edge}: dangling input, node {src.id!r} lists no output "
                                f"{spec.source_output!r} (outputs: {sorted(src.outputs)})")
                continue
            out_t = src.outputs[spec.source_output]
            cls = classes.get(n.id)
            want = cls.input_types(n).get(spec.name, (None, False))[0] if cls else None
            if want is not None and out_t != want.TYPE:
                problems.append(f"{g.path}:{spec.line}: {edge}: type mismatch, {src.id}/{spec.source_output} "
                                f"publishes {out_t} but {n.id}.{spec.name} takes {want.TYPE}")
    problems += _cycles(g)
    problems += check_processes(g)
    return problems


def check_processes(g: Graph) -> list[str]:
    """The `process:` groups (bus.container): each of two or more nodes, no source among them (a
    source's loop is its own, and the supervisor stops the sources alone), one host and one nice, and
    no path between two of its nodes through a node outside it (a message leaving the process and
    coming back in: under back-pressure the one thread would wait on itself)."""
    problems: list[str] = []
    for name, ids in g.processes().items():
        first = g.nodes[ids[0]]
        where = f"{g.path}:{first.process_line or first.line}: process {name!r}"
        if len(ids) < 2:
            problems.append(f"{where}: only node {ids[0]!r} is in it (a process of its own is the default: "
                            f"drop `process:` or put another node in it)")
        for nid in ids:
            if not g.nodes[nid].inputs:
                problems.append(f"{g.path}:{g.nodes[nid].process_line}: process {name!r}: node {nid!r} is a "
                                f"source (no inputs); a source runs in a process of its own")
        for key in ("host", "nice", "respawn"):
            values = {getattr(g.nodes[nid], key) for nid in ids}
            if len(values) > 1:
                problems.append(f"{where}: its nodes differ in {key} ({', '.join(f'{nid}: {getattr(g.nodes[nid], key)!r}' for nid in ids)}): one process has one")
        for nid, i in _reentries(g, set(ids)):
            problems.append(f"{g.path}:{i.line}: process {name!r}: input {nid}.{i.name} comes from "
                            f"{i.source_node!r}, which is fed from the process itself: a message would "
                            f"leave the process and come back (put {i.source_node!r} in it too, or "
                            f"leave {nid!r} out)")
    return problems


def _reentries(g: Graph, members: set) -> list:
    """(node id, InputSpec) of each input of a member fed by a node outside `members` that is itself
    fed from them (a message leaving the process and coming back in)."""
    downstream: set = set()     # outside nodes reachable downstream from the members
    for nid in g.topological_order():
        if nid not in members and any(i.source_node in members or i.source_node in downstream
                                      for i in g.nodes[nid].inputs.values()):
            downstream.add(nid)
    return [(nid, i) for nid in g.nodes if nid in members
            for i in g.nodes[nid].inputs.values() if i.source_node in downstream]


COMPOSED = "stages"


def compose(g: Graph, name: str = COMPOSED) -> list[str]:
    """`--compose`: every node that may share a process put in one, `name` (bus.container), so that a
    user need not write `process:` per graph. A node may when it has inputs (a source runs alone),
    says no `process:`, `host:` or `nice:` of its own, is respawned as by default, and its type does
    not ask for a process of its own (Node.composable: the pose detector, whose cameras detect in
    parallel); a node fed by an outside node that the others feed is left out (a message would
    leave the process and come back: check_processes). The ids put in it (file order); none when
    fewer than two may be."""
    members = set()
    for n in g.nodes.values():
        try:
            cls = node_class(n.type, g.types)
        except Exception:      # named by check_graph
            continue
        if n.inputs and not n.process and n.host is None and not n.nice and n.respawn and cls.composable:
            members.add(n.id)
    while True:
        back = {nid for nid, _ in _reentries(g, members)}
        if not back:
            break
        members -= back
    if len(members) < 2:
        return []
    ids = [nid for nid in g.nodes if nid in members]
    for nid in ids:
        g.nodes[nid].process = name
    return ids


def _cycles(g: Graph) -> list[str]:
    state, stack, out = {}, [], []

    def visit(nid):
        state[nid] = 1
        stack.append(nid)
        for spec in g.nodes[nid].inputs.values():
            up = spec.source_node
            if up not in g.nodes:
                continue
            if state.get(up) == 1:
                cyc = stack[stack.index(up):] + [up]
                out.append(f"{g.path}:{spec.line}: cycle {' <- '.join(cyc)} (edge {spec.topic} -> {nid}.{spec.name})")
            elif up not in state:
                visit(up)
        stack.pop()
        state[nid] = 2

    for nid in g.nodes:
        if nid not in state:
            visit(nid)
    return out


def ephemeral_port_range() -> tuple[int, int]:
    """The ports this machine's kernel hands to outgoing connections (Linux's default elsewhere)."""
    try:
        low, high = Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()
        return int(low), int(high)
    except (OSError, ValueError):
        return 32768, 60999


def ports_in_ephemeral_range(g: Graph) -> list[int]:
    """The tcp ports of a graph that an outgoing connection on this machine may hold when a node
    comes to bind them (the bind then waits, and fails if the port stays taken)."""
    if g.transport != "tcp":
        return []
    low, high = ephemeral_port_range()
    ports = []
    for nid in g.nodes:
        ep = endpoints(g, nid, "")
        ports += [q for q in (int(ep[k].rsplit(":", 1)[1]) for k in ("bind_reliable", "bind_latest")) if low <= q <= high]
    return ports


def endpoints(g: Graph, node_id: str, run_dir: str) -> dict:
    """The reliable and latest endpoints of a node's publisher (connect side and bind side)."""
    n = g.nodes[node_id]
    if g.transport == "ipc":
        base = f"ipc://{run_dir}/{node_id}"
        return {"reliable": base + ".r", "latest": base + ".l", "bind_reliable": base + ".r", "bind_latest": base + ".l"}
    idx = list(g.nodes).index(node_id)
    port = n.port if isinstance(n.port, int) else g.base_port + 2 * idx
    host = n.host or "127.0.0.1"
    bind_host = g.bind if n.host in (None, "localhost", "127.0.0.1") else n.host
    return {"reliable": f"tcp://{host}:{port}", "latest": f"tcp://{host}:{port + 1}",
            "bind_reliable": f"tcp://{bind_host}:{port}", "bind_latest": f"tcp://{bind_host}:{port + 1}"}


def node_runtime_spec(g: Graph, node_id: str, run_dir: str, control: str | None,
                      extra_subscribers: dict | None = None, running: set | None = None) -> dict:
    """Everything a node process needs, as JSON-able data (written by the supervisor).

    `running`: the nodes started in this run (all by default); a node waits for the consumers
    among them (and `extra_subscribers`, e.g. the recorder) before it publishes its first message.
    """
    n = g.nodes[node_id]
    outputs = {}
    for oname in n.outputs:
        expect = {RELIABLE: 0, LATEST: 0}
        consumers: dict = {RELIABLE: [], LATEST: []}
        local = []
        for cid, spec in g.consumers(node_id, oname):
            if g.same_process(node_id, cid):
                # handed over inside the process (bus.container), not waited for on the wire
                local.append([cid, spec.name])
            elif running is None or cid in running:
                expect[spec.mode] += 1
                consumers[spec.mode].append(cid)
        for mode, k in (extra_subscribers or {}).get(f"{node_id}/{oname}", {}).items():
            expect[mode] += k
        outputs[oname] = {"topic": f"{node_id}/{oname}", "expect": expect, "consumers": consumers}
        if local:
            outputs[oname]["local"] = local
    inputs = {}
    for iname, spec in n.inputs.items():
        ep = endpoints(g, spec.source_node, run_dir)
        inputs[iname] = {"topic": spec.topic, "endpoint": ep[spec.mode], "mode": spec.mode, "queue": spec.queue}
        if g.same_process(node_id, spec.source_node):
            inputs[iname]["local"] = True     # handed over by its publisher in this process
        if spec.max_lag_s is not None:
            inputs[iname]["max_lag_s"] = spec.max_lag_s
    return {"id": node_id, "type": n.type, "class": node_target(n.type, g.types), "params": n.params,
            "inputs": inputs, "outputs": outputs, "nice": n.nice, "process": n.process,
            "endpoints": endpoints(g, node_id, run_dir), "control": control, "keys": keys_dir(g)}


def keys_dir(g: Graph) -> str | None:
    """The CURVE keys of a tcp graph: `keys:` in the file, else .keys/ beside it; None for ipc."""
    if g.transport != "tcp":
        return None
    if g.keys:
        return str((Path(g.path).resolve().parent / str(g.keys)).resolve())
    return str(Path(g.path).resolve().parent / ".keys")
