"""JSON Schema of the spec with every registered plugin's config in place, for YAML editors."""

from __future__ import annotations

from .registry import Registry, get_registry
from .spec import SHORTHAND_SET_SOURCE, Spec

TEMPLATE = "#/$defs/{model}"


def plugin_config_schema(kind: str, name: str, cls) -> tuple[dict, dict]:
    """A plugin's config schema and its nested models, named apart from every other plugin's."""
    prefix = f"{kind}.{name}."
    config = cls.Config.model_json_schema(ref_template="#/$defs/" + prefix + "{model}")
    return config, {prefix + key: value for key, value in config.pop("$defs", {}).items()}


def _choices(kind: str, registry: Registry, defs: dict, extra: dict | None = None) -> dict:
    options = []
    for name in registry.names(kind):
        cls = registry.get(kind, name).cls
        config, nested = plugin_config_schema(kind, name, cls)
        defs.update(nested)
        properties = {"type": {"const": name}, "config": config}
        properties.update(extra or {})
        options.append({"type": "object", "title": name, "properties": properties, "required": ["type"],
                        "additionalProperties": False, "description": (cls.__doc__ or "").strip().split("\n")[0]})
    return {"anyOf": options}


def spec_schema(registry: Registry | None = None) -> dict:
    registry = registry or get_registry()
    schema = Spec.model_json_schema(ref_template=TEMPLATE)
    defs = schema.setdefault("$defs", {})
    depends = defs["SensorRef"]["properties"]["depends_on"]
    defs["SensorChoice"] = _choices("sensors", registry, defs, {"depends_on": depends})
    defs["PolicyChoice"] = _choices("policies", registry, defs)
    defs["SolverChoice"] = _choices("solvers", registry, defs)
    defs["DynamicsChoice"] = _choices("dynamics", registry, defs)
    sources = _choices("set_sources", registry, defs)
    if SHORTHAND_SET_SOURCE in registry.names("set_sources"):
        shorthand = next(o for o in sources["anyOf"] if o["title"] == SHORTHAND_SET_SOURCE)
        sources["anyOf"].append({**shorthand["properties"]["config"], "title": f"{SHORTHAND_SET_SOURCE} (shorthand)"})
    defs["SetSourceChoice"] = sources
    props = schema["properties"]
    _replace_ref(props["obstacles"], "#/$defs/SetSourceRef", "#/$defs/SetSourceChoice")
    props["sensor"] = {"$ref": "#/$defs/SensorChoice", "description": props["sensor"].get("description", "")}
    props["policy"] = {"$ref": "#/$defs/PolicyChoice", "description": props["policy"].get("description", "")}
    solver = defs["AnalysisSpec"]["properties"]["solver"]
    defs["AnalysisSpec"]["properties"]["solver"] = {"$ref": "#/$defs/SolverChoice", "description": solver.get("description", "")}
    dyn = defs["SystemSpec"]["properties"]["dynamics"]
    for option in dyn.get("anyOf", []):
        if option.get("$ref") == "#/$defs/PluginRef":
            option["$ref"] = "#/$defs/DynamicsChoice"
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "visreach spec"
    return schema


def _replace_ref(node, old: str, new: str) -> None:
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "$ref" and value == old:
                node[key] = new
            else:
                _replace_ref(value, old, new)
    elif isinstance(node, list):
        for item in node:
            _replace_ref(item, old, new)
