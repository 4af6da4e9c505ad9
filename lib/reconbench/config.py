"""Typed configuration: params.yaml sections become dataclasses, with profiles.

Layout::

    params.yaml               profile: default     # which profile's overrides apply
                              seed: 0
                              ingest: {...}        # base values for each stage section
                              poses: {...}
                              mvs: {tabletop: *t}  # what a family shares with an ingest source (YAML anchor)
    params/<family>.yaml      mvs: {...}           # the rest of each model family's base section
    profiles/<name>.yaml      ingest: {...}        # one file per profile: overrides, merged recursively
                              mvs: {...}           # into the base sections (default.yaml: all empty)

`load_raw` returns params.yaml with each `params/<family>.yaml` merged into its section and the profile
files under `profiles:` (a params.yaml may also hold everything inline, as small test repos do). Why
files: DVC re-reads every params file it tracks once per stage, so each stage should parse only its own
family's section and the active profile's file (dvc.yaml tracks `params/${key}.yaml` and
`profiles/${profile}.yaml`); one params.yaml of every family made the no-op `dvc repro` 0.25 s slower.
A section's top-level key lives in exactly one of params.yaml and its family file.

A misspelt key raises `ConfigError` naming the key and listing the valid ones.

This module is also the one writer of these files (the end of it): `set_profile` and `add_source` edit one
line in place, `write_raw` writes a whole `load_raw` dict back; each replaces a file atomically.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import re
import types
import typing
from pathlib import Path
from typing import Any, TypeVar

import yaml

T = TypeVar("T")

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_PARAMS = REPO_ROOT / "params.yaml"


class ConfigError(ValueError):
    """A parameter is unknown, missing or of the wrong type."""


def deep_merge(base: dict, override: dict) -> dict:
    """Recursively merge `override` into a copy of `base` (dicts merge, everything else replaces)."""
    out = copy.deepcopy(base)
    for k, v in (override or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


PROFILES_DIR = "profiles"
SECTIONS_DIR = "params"


# libyaml's parser where PyYAML was built with it (same safe schema, ~10x faster: every stage and CLI call reads
# the params files)
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load_yaml_text(text: str) -> Any:
    """yaml.safe_load of `text` with `SAFE_LOADER`."""
    return yaml.load(text, Loader=SAFE_LOADER)


def _load_yaml(path: Path) -> Any:
    try:
        return load_yaml_text(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from e


def profile_files(params_path: str | Path) -> dict[str, Path]:
    """name -> `profiles/<name>.yaml` beside a params file (empty when there is no profiles folder)."""
    folder = Path(params_path).parent / PROFILES_DIR
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))} if folder.is_dir() else {}


def section_files(params_path: str | Path) -> dict[str, Path]:
    """section -> `params/<section>.yaml` beside a params file (empty when there is no params folder)."""
    folder = Path(params_path).parent / SECTIONS_DIR
    return {p.stem: p for p in sorted(folder.glob("*.yaml"))} if folder.is_dir() else {}


def _load_section_file(path: Path) -> dict:
    """The section that `params/<section>.yaml` holds, under its one top-level key `<section>`."""
    data = _load_yaml(path)
    if not isinstance(data, dict) or set(data) != {path.stem} or not isinstance(data[path.stem], dict):
        raise ConfigError(f"{path}: expected one top-level key {path.stem!r} holding that section's mapping, "
                          f"got {sorted(data) if isinstance(data, dict) else type(data).__name__}")
    return data[path.stem]


def load_raw(path: str | Path = DEFAULT_PARAMS) -> dict:
    """params.yaml as a dict, each `params/<section>.yaml` merged into its section, and every profile
    (`profiles/<name>.yaml`, or inline) under `profiles`."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: params file not found")
    raw = _load_yaml(path)
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping of sections, got {type(raw).__name__}")
    for name, file in section_files(path).items():
        part = _load_section_file(file)
        here = raw.get(name) or {}
        if not isinstance(here, dict):
            raise ConfigError(f"{path}: section {name!r} must be a mapping (the rest of it is in {file})")
        twice = sorted(set(here) & set(part))
        if twice:
            raise ConfigError(f"{name}.{twice[0]} is defined both in {path} and in {file}; keep one")
        raw[name] = {**here, **part}
    files = profile_files(path)
    if files:
        inline = raw.get("profiles") or {}
        twice = sorted(set(inline) & set(files))
        if twice:
            raise ConfigError(f"{path}: profile(s) {twice} defined both inline and in {path.parent / PROFILES_DIR}/; "
                              f"keep one")
        raw["profiles"] = {**inline, **{name: _load_yaml(p) for name, p in files.items()}}
    return raw


def resolve(raw: dict, profile: str | None = None) -> dict:
    """The effective params: base sections with the active profile's overrides merged in."""
    profiles = raw.get("profiles", {}) or {}
    name = profile or raw.get("profile", "default")
    if name not in profiles:
        raise ConfigError(f"profile {name!r} is not defined; valid profiles: {sorted(profiles)}")
    base = {k: v for k, v in raw.items() if k not in ("profiles",)}
    out = deep_merge(base, profiles[name] or {})
    out["profile"] = name
    return out


# Top-level params.yaml keys besides the registered model families (reconbench.families.FAMILIES).
KNOWN_SECTIONS: tuple[str, ...] = ("profile", "seed", "families", "ingest", "poses", "reconstruct", "flow", "profiles")


def check_sections(raw: dict, where: str = "params.yaml") -> dict:
    """`raw` (as loaded by `load_raw`) if its top-level keys and each profile's keys are known sections or
    registered families; else ConfigError naming the key and listing both (a misspelt section such as
    `volumetirc:` would otherwise be ignored silently)."""
    from reconbench.families import FAMILIES

    known = set(KNOWN_SECTIONS) | set(FAMILIES)
    scopes = [(where, raw)] + [(f"{where} profiles.{name}", prof) for name, prof in
                               (raw.get("profiles") or {}).items() if isinstance(prof, dict)]
    bad = [name for name, prof in (raw.get("profiles") or {}).items() if prof is not None and not isinstance(prof, dict)]
    if bad:
        raise ConfigError(f"{where}: profile(s) {sorted(map(str, bad))} are not mappings of sections")
    for scope, mapping in scopes:
        unknown = sorted(str(k) for k in mapping if k not in known or (scope != where and k in ("profile", "profiles")))
        if unknown:
            raise ConfigError(f"{scope}: unknown top-level key(s) {unknown}; known sections: "
                              f"{sorted(KNOWN_SECTIONS)}, registered families: {sorted(FAMILIES)}")
    return raw


def validate_params(params_path: str | Path = DEFAULT_PARAMS, profile: str | None = None) -> dict:
    """Every params file (params.yaml, each `params/<family>.yaml`, the profile's file) checked as the
    stages will read it, before any stage runs: the sections' typed configs (ingest with each source's
    options, poses, flow, every family listed in `families`), with the profile `profile` (default: the
    active one) applied. Returns the resolved params; ConfigError (one line naming the key) otherwise."""
    from reconbench.families import FAMILIES
    from reconbench.families.runner import family_config
    from reconbench.flows import FlowConfig
    from reconbench.ingest import IngestConfig
    from reconbench.ingest.registry import check_options
    from reconbench.poses import PosesConfig

    params_path = Path(params_path)
    raw = check_sections(load_raw(params_path), str(params_path))
    params = resolve(raw, profile)
    where = f"{params_path} (profile {params['profile']!r})"
    seed = params.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError(f"{where}: seed: expected an integer, got {_shown(seed)}")
    families = params.get("families", list(FAMILIES))
    if not isinstance(families, list) or any(not isinstance(f, str) or f not in FAMILIES for f in families):
        raise ConfigError(f"{where}: families: expected a list of registered families {sorted(FAMILIES)}, "
                          f"got {families!r}")

    def check(what: str, build) -> Any:
        try:
            return build()
        except ConfigError as e:
            import re

            key = str(e).split(":", 1)[0]
            unknown = re.search(r"unknown key\(s\) \['([^']+)'", str(e))   # the misspelt key is in the message
            file = _file_of_key(params_path, params["profile"], f"{key}.{unknown[1]}" if unknown else key, what)
            raise ConfigError(f"{file} (profile {params['profile']!r}): {e}") from e

    ingest = check("ingest", lambda: from_dict(IngestConfig, params.get("ingest", {}), "ingest"))
    for src in ingest.sources:
        check("ingest", lambda: check_options(src))
    check("poses", lambda: from_dict(PosesConfig, params.get("poses", {}), "poses"))
    check("flow", lambda: from_dict(FlowConfig, params.get("flow", {}), "flow"))
    for fam in families:
        check(fam, lambda: family_config(fam, params))
    return params


def _file_of_key(params_path: Path, profile: str, dotted: str, section: str) -> Path:
    """The params file that sets `dotted` (e.g. "mvs.models.mvsnet.train.lr") for `profile`: the profile's
    own file when it sets it, else the section's `params/<section>.yaml` when that holds it, else params.yaml."""
    import re

    keys = [k for k in re.split(r"\.|\[\d+\]", dotted.strip()) if k] if re.fullmatch(r"[\w.\[\]-]+", dotted.strip()) \
        else [section]

    def has(data: Any, path: list[str]) -> bool:
        for k in path:
            if not isinstance(data, dict):
                return True       # a list or scalar on the way: the file sets this part
            if k not in data:
                return False
            data = data[k]
        return True

    prof = profile_files(params_path).get(profile)
    if prof is not None and has(_load_yaml(prof), keys):
        return prof
    sec = section_files(params_path).get(keys[0])
    if sec is not None and has(_load_yaml(sec), keys):
        return sec
    return params_path


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def from_dict(cls: type[T], data: Any, where: str) -> T:
    """Build dataclass `cls` from a dict, recursing into nested dataclass fields.

    Unknown keys raise ConfigError listing the valid keys; missing required fields too.
    """
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__} {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; valid keys: {sorted(fields)}")
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        kwargs[name] = _convert(hints[name], value, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as e:
        raise ConfigError(f"{where}: {e}") from e
    except ValueError as e:  # __post_init__ validation
        raise ConfigError(f"{where}: {e}") from e


def _convert(tp: Any, value: Any, where: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        non_none = [a for a in args if a is not type(None)]
        if len(non_none) == 1:
            return _convert(non_none[0], value, where)
        for a in non_none:  # the first member the value converts to
            try:
                return _convert(a, value, where)
            except ConfigError:
                continue
        raise ConfigError(f"{where}: {value!r} is none of {[getattr(a, '__name__', str(a)) for a in non_none]}")
    if _is_dataclass_type(tp):
        return from_dict(tp, value, where)
    if origin in (list, tuple) and args:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        items = [_convert(args[0], v, f"{where}[{i}]") for i, v in enumerate(value)]
        return items if origin is list else tuple(items)
    if origin is dict and len(args) == 2:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {value!r}")
        return {k: _convert(args[1], v, f"{where}.{k}") for k, v in value.items()}
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"{where}: expected float (a number), got {_shown(value)}{_float_hint(value)}")
    if tp is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{where}: expected int, got {_shown(value)}")
    if tp in (str, bool) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {_shown(value)}")
    if tp is typing.Literal or origin is typing.Literal:
        if value not in args:
            raise ConfigError(f"{where}: {value!r} is not one of {list(args)}")
    return value


def _shown(value: Any) -> str:
    """`value` as the error shows it, with its YAML type: 'true (a boolean)', "'fast' (a string)"."""
    kind = {bool: "a boolean", str: "a string", int: "an integer", float: "a number", list: "a list",
            dict: "a mapping", type(None): "null"}.get(type(value), type(value).__name__)
    return f"{value!r} ({kind})"


def _float_hint(value: Any) -> str:
    """For a string that reads as a number: YAML 1.1 needs a dot in exponent notation (1e-3 is a string)."""
    if isinstance(value, str):
        try:
            float(value)
        except ValueError:
            return ""
        return f"; YAML reads it as a string: write it with a dot and no quotes, e.g. {float(value)!r}"
    return ""


def section(cls: type[T], name: str, params_path: str | Path = DEFAULT_PARAMS, profile: str | None = None) -> T:
    """Load the typed config of section `name` (e.g. "ingest") from params.yaml."""
    params = resolve(load_raw(params_path), profile)
    return from_dict(cls, params.get(name, {}), name)


def to_dict(cfg: Any) -> dict:
    return dataclasses.asdict(cfg)


def params_hash(cfg: Any) -> str:
    """Short stable hash of a config (dataclass or dict), for tagging runs."""
    d = to_dict(cfg) if dataclasses.is_dataclass(cfg) else cfg
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:12]


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """{"a": {"b": 1}} -> {"a.b": 1}; lists are JSON-encoded (for MLflow params)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        elif isinstance(v, (list, tuple)):
            out[key] = json.dumps(v, default=str)[:500]
        else:
            out[key] = v
    return out


# ----------------------------------------------------------------------------- writing params files
# Every write of params.yaml, params/<section>.yaml and profiles/<name>.yaml goes through here: one key or
# list item edited in place (`set_profile`, `add_source`: the other lines stay byte-identical, comments
# included), or a whole load_raw dict written back (`write_raw`, for programmatic edits).

def write_params_text(file: Path, text: str) -> None:
    """Replace `file` by `text` through a temporary file (a crash leaves the old file whole)."""
    from reconbench.atomic import atomic_path

    with atomic_path(file) as tmp:
        tmp.write_text(text)


def set_profile(params_path: Path, profile: str) -> bool:
    """Rewrite the top-level `profile:` line of params.yaml (comments kept); True when it changed."""
    text = params_path.read_text()
    profiles = load_raw(params_path).get("profiles", {}) or {}
    if profile not in profiles:
        raise ConfigError(f"profile {profile!r} is not defined in {params_path}; valid: {sorted(profiles)}")
    new, n = re.subn(r"(?m)^profile:\s*\S+", f"profile: {profile}", text, count=1)
    if n == 0:
        new = f"profile: {profile}\n" + text
    if new == text:
        return False
    write_params_text(params_path, new)
    return True


def _yaml_scalar(value: str | bool) -> str:
    """`value` as a YAML flow scalar: a bool as true/false, a string plain when it reads back as the same
    string, else double-quoted."""
    if isinstance(value, bool):
        return "true" if value else "false"
    plain = str(value)
    try:
        if plain and yaml.safe_load(f"k: {{v: {plain}}}")["k"]["v"] == plain:
            return plain
    except yaml.YAMLError:
        pass
    return json.dumps(plain)  # a JSON string is a valid YAML double-quoted scalar


def _child(node: yaml.Node | None, key: str) -> tuple[yaml.Node, yaml.Node] | None:
    """(key node, value node) of `key` in a composed YAML mapping node, or None."""
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            if isinstance(k, yaml.ScalarNode) and k.value == key:
                return k, v
    return None


def _end_line(node: yaml.Node) -> int:
    """0-based line of the last character of `node` (block collections end where their last value ends)."""
    while not getattr(node, "flow_style", True) and node.value:
        last = node.value[-1]
        node = last[1] if isinstance(node, yaml.MappingNode) else last
    mark = node.end_mark
    # a block scalar (| or >) ends at column 0 of the line after its text
    return mark.line - 1 if mark.column == 0 and mark.line > node.start_mark.line else mark.line


def sources_key(raw: dict) -> list[str]:
    """Where the active profile reads `ingest.sources`: its own override if it has one, else the base list."""
    name = raw.get("profile", "default")
    prof = (raw.get("profiles") or {}).get(name) or {}
    if isinstance(prof.get("ingest"), dict) and "sources" in prof["ingest"]:
        return ["profiles", str(name), "ingest", "sources"]
    return ["ingest", "sources"]


def sources_location(params_path: Path, raw: dict) -> tuple[Path, list[str], str]:
    """(file, key path inside it, name for messages) of the sources list the active profile reads: the
    profile's own file (`profiles/<name>.yaml`) when it overrides `ingest.sources`, else params.yaml."""
    keys = sources_key(raw)
    files = profile_files(params_path)
    if keys[0] == "profiles" and keys[1] in files:
        return files[keys[1]], keys[2:], f"{PROFILES_DIR}/{keys[1]}.yaml ingest.sources"
    return params_path, keys, ".".join(keys)


def with_source(text: str, entry: dict[str, str], where: str, keys: list[str], current: list) -> str:
    """A params file's `text` with `entry` appended to the list at `keys` (`current`: the active
    sources, to refuse a duplicate name).

    One line is inserted after the list's last item; every other line stays byte-identical (a YAML
    round trip would re-wrap the file). Refuses (ConfigError, one line) where the list is not a block
    list, is an anchor/alias, or already has a source of that name.
    """
    raw = yaml.safe_load(text) or {}
    dotted = ".".join(keys)
    node = yaml.compose(text)
    pair = None
    for k in keys:
        pair = _child(node, k)
        if pair is None:
            raise ConfigError(f"{where}: has no `{dotted}` list; add the source there by hand")
        node = pair[1]
    key_node, seq = pair
    # an alias (`sources: *x`) composes to the anchored node, which starts before its key
    aliased = seq.start_mark.index < key_node.end_mark.index
    anchored = text[key_node.end_mark.index:seq.start_mark.index + 1].lstrip(" :\t")[:1] == "&"
    if not isinstance(seq, yaml.SequenceNode) or seq.flow_style or not seq.value or aliased or anchored:
        raise ConfigError(f"{where}: `{dotted}` is not a plain block list of sources (`- {{...}}` lines); "
                          f"add the source there by hand")
    if any(isinstance(s, dict) and s.get("name") == entry["name"] for s in current):
        raise ConfigError(f"a source named {entry['name']!r} is already in {where} {dotted}; pass --name to "
                          f"choose another")
    lines = text.splitlines(keepends=True)
    at = _end_line(seq)
    newline = "\r\n" if lines[at].endswith("\r\n") else "\n"
    if not lines[at].endswith("\n"):
        lines[at] += newline
    item = ", ".join(f"{k}: {_yaml_scalar(v)}" for k, v in entry.items())
    lines.insert(at + 1, " " * seq.start_mark.column + f"- {{{item}}}" + newline)
    new = "".join(lines)
    # Check the edit did exactly this: the list gained `entry`, nothing else changed.
    new_raw = yaml.safe_load(new)
    target = new_raw
    for k in keys:
        target = target[k]
    added = target.pop() if target and target[-1] == entry else None
    if added is None or new_raw != raw:
        raise ConfigError(f"{where}: could not add the source to `{dotted}` safely; add it there by hand")
    return new


def plan_source(params_path: Path, raw: dict, entry: dict[str, str]) -> tuple[Path, str, str]:
    """(file, its new text, name for messages) for appending `entry` where the active profile of `raw`
    (`load_raw(params_path)`) reads `ingest.sources`; refuses (ConfigError) as `with_source` does."""
    file, keys, label = sources_location(params_path, raw)
    new = with_source(file.read_text(), entry, str(file), keys, resolve(raw)["ingest"]["sources"])
    return file, new, label if file != params_path else f"params.yaml {label}"


def add_reconstruct_source(dvc_yaml: Path, name: str) -> bool:
    """Append `name` to the one-line `- reconstruct_sources: [a, b]` list of dvc.yaml's vars (comments and
    the rest of the file kept), so the source gets its `reconstruct@<name>` stage. True when the list changed;
    False when it already held the name or the file has no such list (a repo without reconstruct stages).
    ConfigError when the list exists in another form, naming the hand edit."""
    text = dvc_yaml.read_text() if dvc_yaml.is_file() else ""
    m = re.search(r"(?m)^(\s*-\s*reconstruct_sources:\s*)\[([^\]\n]*)\]", text)
    if m is None:
        if "reconstruct_sources" in text:
            raise ConfigError(f"{dvc_yaml}: vars reconstruct_sources is not a one-line [a, b] list; add "
                              f"{name} to it by hand for a reconstruct@{name} stage")
        return False
    names = [n.strip() for n in m.group(2).split(",") if n.strip()]
    if name in names:
        return False
    write_params_text(dvc_yaml, text[:m.start()] + m.group(1) + "[" + ", ".join(names + [name]) + "]"
                      + text[m.end():])
    return True


def add_source(params_path: Path, name: str, kind: str, path: str) -> Path:
    """Append a source where the active profile reads `ingest.sources` (params.yaml, or the profile's own
    file); only one line of that file changes. Returns the file edited."""
    file, new, _ = plan_source(params_path, load_raw(params_path), {"name": name, "kind": kind, "path": path})
    write_params_text(file, new)
    return file


def write_raw(raw: dict, path: str | Path = DEFAULT_PARAMS) -> None:
    """Write `raw` (as `load_raw` returns it) back where `load_raw` found each part: a section's keys that
    params.yaml holds now stay there and the rest go to `params/<section>.yaml`; one `profiles/<name>.yaml`
    per profile when the repo keeps its profiles in files (else inline). For programmatic edits (tests,
    tools): YAML anchors are written out expanded; a hand edit keeps the files' comments and anchors."""
    path = Path(path)
    raw = dict(raw)
    on_disk = _load_yaml(path) if path.is_file() else {}
    for name, file in section_files(path).items():
        sec = raw.get(name) or {}
        kept = set((on_disk.get(name) or {}) if isinstance(on_disk, dict) else {})
        write_params_text(file, yaml.safe_dump({name: {k: v for k, v in sec.items() if k not in kept}},
                                              sort_keys=False))
        raw[name] = {k: v for k, v in sec.items() if k in kept}
    if profile_files(path):
        folder = path.parent / PROFILES_DIR
        for name, prof in (raw.get("profiles") or {}).items():
            write_params_text(folder / f"{name}.yaml", yaml.safe_dump(prof or {}, sort_keys=False))
        raw = {k: v for k, v in raw.items() if k != "profiles"}
    write_params_text(path, yaml.safe_dump(raw, sort_keys=False))
