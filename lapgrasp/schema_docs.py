"""The generated reference of scenario and study files: ``docs/schema.md`` (``make schema``).

It reads the keys every type declares beside its class (:mod:`lapgrasp.schema`) and the study reader's JSON
Schema (:func:`lapgrasp.studies.json_schema`), so it sits above both; a test checks the file is current.
"""

from __future__ import annotations

from .controllers import Controller
from .disturbances import Disturbance, Sensor
from .parameters import Payload
from .plant.registry import COMPONENT_TABLES
from .references import Reference
from .schema import keys_table, markdown
from .studies import json_schema
from .tremor import TremorSignal


def reference_document() -> str:
    """``docs/schema.md``: the scenario tables whose types are declared beside their classes."""
    return ("# Scenario schema: the declared types\n\n"
            "Generated from the classes by `make schema` (`lapgrasp.schema_docs.reference_document`; a test checks "
            "that it is current). The other tables and keys are described in `lapgrasp/scenarios.py`'s docstring.\n\n"
            "Any reference also takes `tremor = { amplitude = ..., seed = ... }`: hand tremor [rad] added to it "
            "(teleoperation), with the keys of the tremor disturbance.\n\n" + markdown("reference", Reference)
            + "\n" + markdown("disturbance", Disturbance) + "\n"
            + markdown("controller", Controller) + "\n"
            + "\n".join(["## Hand tremor (`type = \"tremor\"`, `\"tool-tremor\"`, and `tremor = { ... }` of a "
                         "reference or a task path)", "", f"`{TremorSignal.__module__}.TremorSignal`", "",
                         *keys_table(TremorSignal.KEYS), "", "## [disturbance.sensor]", "",
                         f"`{Sensor.__module__}.Sensor`", "", *keys_table(Sensor.KEYS), "", "## [payload]", "",
                         f"A load the frame grasps at t0 (`{Payload.__module__}.Payload`)", "",
                         *keys_table(Payload.KEYS), "",
                         *(line for name, cls in COMPONENT_TABLES.items()
                           for line in (f"## [{name}]", "", f"{(cls.__doc__ or '').strip().splitlines()[0]} "
                                        f"(`{cls.__module__}.{cls.__name__}`, a plant component)", "",
                                        *keys_table(cls.KEYS), ""))]) + "\n" + study_document())


def study_document() -> str:
    """The Markdown reference of study files, from :func:`lapgrasp.studies.json_schema` (one source for both)."""
    schema = json_schema()
    lines = ["# Study files", "", "A study (`lapgrasp sweep STUDY`) runs a base scenario at many points; "
             "`docs/study.schema.json` is the same reference as a JSON Schema.", "",
             "| key | meaning |", "|---|---|"]
    for name, prop in schema["properties"].items():
        if name == "parameters":
            continue
        kind = "one of " + ", ".join(f"`{v}`" for v in prop["enum"]) if "enum" in prop else prop.get("type", "")
        required = " (required)" if name in schema["required"] else ""
        lines.append(f"| `{name}` | {prop.get('description', kind) or kind}{required} |")
    params = schema["properties"]["parameters"]
    lines += ["", "## [parameters]", "", "Each parameter is `{ values = [...] }` or `{ min = ..., max = ... }` "
              "(with `count` for a grid, `log = true` for a logarithmic axis); per-joint gains are "
              f"`<gain>_<joint>` (pattern `{next(iter(params['patternProperties']))}`), a task-space base's "
              "per-axis `kp_x`, `kd_y`, `ki_z`.", "", "| parameter | meaning |", "|---|---|"]
    for name, prop in params["properties"].items():
        text = (prop.get("description") or "-").replace("<", "&lt;").replace(">", "&gt;")  # not HTML tags
        lines.append(f"| `{name}` | {text} |")
    return "\n".join(lines) + "\n"
