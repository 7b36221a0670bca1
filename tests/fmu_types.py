"""Typed test FMUs (FMI 2.0 and 3.0 co-simulation), built by the tests from C of their own.

Index: `FMI3_TYPES`, `FMI2_TYPES`, `build_typed`.

`build_typed(folder, fmi=3)` writes ``typed3.fmu`` (``typed2.fmu`` for FMI 2.0):
for every variable type T of that FMI version an input ``u_T`` and an output
``y_T``, and an output ``count`` (the number of steps done, n). After each
step (and after initialisation, with n = 0) the outputs are

- floats: y = u + n/2 (Float64, Real) or u + n/4 (Float32);
- integers: y = u + n in T's own width (wrapping as C does); an FMI 2.0
  Enumeration (items 1..3): y = (u - 1 + n) mod 3 + 1;
- Boolean: y = u xor (n odd).

Parameters: ``stop_at`` (s): the step that would end at or after it ends the
run (FMI 3.0: the step is done and ``terminateSimulation`` set; FMI 2.0: doStep
returns Discard without stepping and ``fmi2Terminated`` is true, fmpy's
reading); ``discard_at`` (s): doStep returns Discard with no terminate request,
after logging why; FMI 3.0: ``event_at`` (s): every step from then on sets
``eventHandlingNeeded``; ``early_at`` (s): that step returns early (half done,
``earlyReturn`` true, status OK) although the importer did not allow it;
``label`` (String) and, FMI 3.0, ``blob`` (Binary): start values only, read
back through ``label_length``/``blob_length`` (Int32/Integer outputs). Outputs of
the types that are no ports: the String output ``text`` is ``"<label><tag> <n // 2>"``
(``tag`` a String input, empty at start)
(it changes every second step) and, FMI 3.0, the Binary output ``data`` is the
two bytes (n // 2 mod 256, blob size mod 256). Every getter and setter refuses a value
reference of another type ("Get Float64 is not allowed for value reference 2",
as the Reference FMUs say), so an importer that calls the wrong one fails. Functions the model does
not implement are stubs returning Error (`fmi3_integrator.stubs`). Compiled
with the C compiler against fmpy's headers.
"""

from __future__ import annotations

import shutil
import subprocess
import sysconfig
import zipfile
from pathlib import Path

from fmi3_integrator import stubs

#: FMI 3.0 type -> (C type, union field of the model's store, start value text)
FMI3_TYPES = {
    "Float64": ("fmi3Float64", "f", "0.25"), "Float32": ("fmi3Float32", "f32", "0.5"),
    "Int8": ("fmi3Int8", "i", "120"), "UInt8": ("fmi3UInt8", "u", "250"),
    "Int16": ("fmi3Int16", "i", "-7"), "UInt16": ("fmi3UInt16", "u", "65530"),
    "Int32": ("fmi3Int32", "i", "-3"), "UInt32": ("fmi3UInt32", "u", "7"),
    "Int64": ("fmi3Int64", "i", "-5"), "UInt64": ("fmi3UInt64", "u", "9"),
    "Boolean": ("fmi3Boolean", "b", "true"),
}
#: FMI 2.0 type -> (C type of its get/set call, union field, start value text)
FMI2_TYPES = {
    "Real": ("fmi2Real", "f", "0.25"), "Integer": ("fmi2Integer", "i", "-3"),
    "Boolean": ("fmi2Boolean", "b", "true"), "Enumeration": ("fmi2Integer", "i", "2"),
}


def _variables(fmi: int) -> list[dict]:
    """The model's variables: name, type, causality, variability, start (text or None), vr."""
    types = FMI3_TYPES if fmi == 3 else FMI2_TYPES
    real = "Float64" if fmi == 3 else "Real"
    integer = "Int32" if fmi == 3 else "Integer"
    out = []
    if fmi == 3:
        out.append(dict(name="time", type="Float64", causality="independent", variability="continuous", start=None))
    for t, (_, _, start) in types.items():
        cont = t in ("Float64", "Float32", "Real")
        out.append(dict(name=f"u_{t}", type=t, causality="input", variability="continuous" if cont else "discrete",
                        start=start))
        out.append(dict(name=f"y_{t}", type=t, causality="output", variability="discrete", start=None))
    out.append(dict(name="count", type=integer, causality="output", variability="discrete", start=None))
    out.append(dict(name="stop_at", type=real, causality="parameter", variability="fixed", start="1e9"))
    out.append(dict(name="discard_at", type=real, causality="parameter", variability="fixed", start="1e9"))
    out.append(dict(name="label", type="String", causality="parameter", variability="fixed", start="typed"))
    out.append(dict(name="label_length", type=integer, causality="output", variability="discrete", start=None))
    out.append(dict(name="text", type="String", causality="output", variability="discrete", start=None))
    out.append(dict(name="tag", type="String", causality="input", variability="discrete", start=""))
    if fmi == 3:
        out.append(dict(name="data", type="Binary", causality="output", variability="discrete", start=None))
    if fmi == 3:
        out.append(dict(name="event_at", type=real, causality="parameter", variability="fixed", start="1e9"))
        out.append(dict(name="early_at", type=real, causality="parameter", variability="fixed", start="1e9"))
        out.append(dict(name="blob", type="Binary", causality="parameter", variability="fixed", start="0a0b0c"))
        out.append(dict(name="blob_length", type=integer, causality="output", variability="discrete", start=None))
    for vr, v in enumerate(out):
        v["vr"] = vr
    return out


def _model_description(fmi: int, variables: list[dict]) -> str:
    ident = f"typed{fmi}"
    outputs = [v for v in variables if v["causality"] == "output"]
    if fmi == 3:
        rows = []
        for v in variables:
            attrs = f'name="{v["name"]}" valueReference="{v["vr"]}" causality="{v["causality"]}" ' \
                    f'variability="{v["variability"]}"'
            if v["causality"] == "output":
                attrs += ' initial="calculated"'
            if v["type"] in ("String", "Binary") and v["start"] is None:
                rows.append(f'<{v["type"]} {attrs}/>')
            elif v["type"] in ("String", "Binary"):
                rows.append(f'<{v["type"]} {attrs}><Start value="{v["start"]}"/></{v["type"]}>')
            else:
                rows.append(f'<{v["type"]} {attrs}' + (f' start="{v["start"]}"' if v["start"] else "") + "/>")
        structure = "".join(f'<Output valueReference="{v["vr"]}"/>' for v in outputs) + \
            "".join(f'<InitialUnknown valueReference="{v["vr"]}"/>' for v in outputs)
        return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="{ident}" instantiationToken="{{{ident}}}">
  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true"/>
  <ModelVariables>
    {chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure>{structure}</ModelStructure>
</fmiModelDescription>
"""
    rows = []
    for v in variables:
        attrs = f'name="{v["name"]}" valueReference="{v["vr"]}" causality="{v["causality"]}" ' \
                f'variability="{v["variability"]}"' + (' initial="calculated"' if v["causality"] == "output" else "")
        start = f' start="{v["start"]}"' if v["start"] is not None else ""
        elem = (f'<Enumeration declaredType="Mode"{start}/>' if v["type"] == "Enumeration"
                else f'<{v["type"]}{start}/>')
        rows.append(f"<ScalarVariable {attrs}>{elem}</ScalarVariable>")
    index = {v["vr"]: i + 1 for i, v in enumerate(variables)}
    unknowns = "".join(f'<Unknown index="{index[v["vr"]]}"/>' for v in outputs)
    return f"""<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="{ident}" guid="{{{ident}}}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{ident}" canHandleVariableCommunicationStepSize="true"/>
  <TypeDefinitions>
    <SimpleType name="Mode"><Enumeration><Item name="a" value="1"/><Item name="b" value="2"/><Item name="c" value="3"/>
    </Enumeration></SimpleType>
  </TypeDefinitions>
  <ModelVariables>
    {chr(10).join(rows)}
  </ModelVariables>
  <ModelStructure><Outputs>{unknowns}</Outputs><InitialUnknowns>{unknowns}</InitialUnknowns></ModelStructure>
</fmiModelDescription>
"""


def _start_c(v: dict) -> str:
    """C statement giving variable v its start value in the store."""
    field = (FMI3_TYPES | FMI2_TYPES).get(v["type"], (None, None))[1]
    if v["start"] is None or field is None:
        return ""
    text = {"true": "1", "false": "0"}.get(v["start"], v["start"])
    return f"m->v[{v['vr']}].{field} = {text};"


def _update_c(fmi: int, variables: list[dict]) -> str:
    """The outputs from the inputs and n (the module docstring's table)."""
    by = {v["name"]: v["vr"] for v in variables}
    types = FMI3_TYPES if fmi == 3 else FMI2_TYPES
    lines = []
    for t, (ctype, field, _) in types.items():
        u, y = by[f"u_{t}"], by[f"y_{t}"]
        if t in ("Float64", "Real"):
            lines.append(f"m->v[{y}].f = m->v[{u}].f + 0.5 * m->n;")
        elif t == "Float32":
            lines.append(f"m->v[{y}].f32 = m->v[{u}].f32 + 0.25f * (float)m->n;")
        elif t == "Boolean":
            lines.append(f"m->v[{y}].b = m->v[{u}].b ^ (int)(m->n & 1);")
        elif t == "Enumeration":
            lines.append(f"m->v[{y}].i = (m->v[{u}].i - 1 + m->n) % 3 + 1;")
        elif field == "i":
            lines.append(f"m->v[{y}].i = ({ctype})(m->v[{u}].i + m->n);")
        else:
            lines.append(f"m->v[{y}].u = ({ctype})(m->v[{u}].u + (uint64_t)m->n);")
    lines.append(f"m->v[{by['count']}].i = m->n;")
    lines.append(f"m->v[{by['label_length']}].i = (int64_t)strlen(m->label);")
    lines.append('snprintf(m->text, sizeof m->text, "%s%s %lld", m->label, m->tag, (long long)(m->n / 2));')
    if fmi == 3:
        lines.append(f"m->v[{by['blob_length']}].i = (int64_t)m->blob_size;")
        lines.append("m->data[0] = (unsigned char)(m->n / 2); m->data[1] = (unsigned char)m->blob_size;")
    return "\n    ".join(lines)


_COMMON = r'''
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
typedef union { double f; float f32; int64_t i; uint64_t u; int b; } V;
'''


def _source(fmi: int, variables: list[dict]) -> str:
    n = len(variables)
    tags = {v["vr"]: v["type"] for v in variables}
    by = {v["name"]: v["vr"] for v in variables}
    type_names = sorted(set(tags.values()))
    type_of = ", ".join(str(type_names.index(tags[vr])) for vr in range(n))
    starts = "\n    ".join(filter(None, map(_start_c, variables)))
    update = _update_c(fmi, variables)
    code = {t: i for i, t in enumerate(type_names)}
    if fmi == 3:
        head = _COMMON + f'''#include "fmi3Functions.h"
enum {{ NVR = {n} }};
static const int TYPE_OF[NVR] = {{{type_of}}};
typedef struct {{ V v[NVR]; int64_t n; char *label; unsigned char *blob; size_t blob_size; double t;
                 char text[128]; char tag[32]; unsigned char data[2];
                 fmi3InstanceEnvironment env; fmi3LogMessageCallback log; }} Inst;
static void say(Inst *m, fmi3Status s, const char *cat, const char *msg) {{ if (m->log) m->log(m->env, s, cat, msg); }}
static fmi3Status refuse(Inst *m, const char *what, fmi3ValueReference vr) {{
    char msg[128]; snprintf(msg, sizeof msg, "%s is not allowed for value reference %u", what, (unsigned)vr);
    say(m, fmi3Error, "logStatusError", msg); return fmi3Error;
}}
static void update(Inst *m) {{
    {update}
}}
const char* fmi3GetVersion(void) {{ return fmi3Version; }}
fmi3Status fmi3SetDebugLogging(fmi3Instance i, fmi3Boolean on, size_t n, const fmi3String c[]) {{ return fmi3OK; }}
fmi3Instance fmi3InstantiateCoSimulation(fmi3String name, fmi3String token, fmi3String res, fmi3Boolean vis,
    fmi3Boolean logOn, fmi3Boolean ev, fmi3Boolean er, const fmi3ValueReference req[], size_t nreq,
    fmi3InstanceEnvironment env, fmi3LogMessageCallback log, fmi3IntermediateUpdateCallback iu) {{
    Inst *m = calloc(1, sizeof(Inst));
    m->env = env; m->log = log;
    {starts}
    m->label = strdup("typed");
    m->blob_size = 3; m->blob = malloc(3); m->blob[0] = 10; m->blob[1] = 11; m->blob[2] = 12;
    return m;
}}
void fmi3FreeInstance(fmi3Instance i) {{ Inst *m = i; if (!m) return; free(m->label); free(m->blob); free(m); }}
fmi3Status fmi3EnterInitializationMode(fmi3Instance i, fmi3Boolean td, fmi3Float64 tol, fmi3Float64 t0,
    fmi3Boolean sd, fmi3Float64 t1) {{ ((Inst*)i)->t = t0; return fmi3OK; }}
fmi3Status fmi3ExitInitializationMode(fmi3Instance i) {{ update(i); return fmi3OK; }}
fmi3Status fmi3Terminate(fmi3Instance i) {{ return fmi3OK; }}
fmi3Status fmi3Reset(fmi3Instance i) {{ return fmi3Error; }}
'''
        for t, (ctype, field, _) in FMI3_TYPES.items():
            head += f'''fmi3Status fmi3Get{t}(fmi3Instance i, const fmi3ValueReference vr[], size_t n, {ctype} v[], size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] >= NVR || TYPE_OF[vr[k]] != {code[t]}) return refuse(m, "Get {t}", vr[k]);
        v[k] = ({ctype})(vr[k] == 0 ? m->t : m->v[vr[k]].{field});
    }}
    return fmi3OK;
}}
fmi3Status fmi3Set{t}(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const {ctype} v[], size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] >= NVR || TYPE_OF[vr[k]] != {code[t]} || vr[k] == 0) return refuse(m, "Set {t}", vr[k]);
        m->v[vr[k]].{field} = v[k];
    }}
    return fmi3OK;
}}
'''
        head += f'''fmi3Status fmi3GetString(fmi3Instance i, const fmi3ValueReference vr[], size_t n, fmi3String v[], size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] != {by["label"]} && vr[k] != {by["text"]} && vr[k] != {by["tag"]}) return refuse(m, "Get String", vr[k]);
        v[k] = vr[k] == {by["text"]} ? m->text : vr[k] == {by["tag"]} ? m->tag : m->label;
    }}
    return fmi3OK;
}}
fmi3Status fmi3SetString(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const fmi3String v[], size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] == {by["tag"]}) {{ snprintf(m->tag, sizeof m->tag, "%s", v[k]); continue; }}
        if (vr[k] != {by["label"]}) return refuse(m, "Set String", vr[k]);
        free(m->label); m->label = strdup(v[k]);
    }}
    return fmi3OK;
}}
fmi3Status fmi3GetBinary(fmi3Instance i, const fmi3ValueReference vr[], size_t n, size_t sizes[], fmi3Binary v[],
    size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] == {by["data"]}) {{ sizes[k] = 2; v[k] = m->data; continue; }}
        if (vr[k] != {by["blob"]}) return refuse(m, "Get Binary", vr[k]);
        sizes[k] = m->blob_size; v[k] = m->blob;
    }}
    return fmi3OK;
}}
fmi3Status fmi3SetBinary(fmi3Instance i, const fmi3ValueReference vr[], size_t n, const size_t sizes[],
    const fmi3Binary v[], size_t nv) {{
    Inst *m = i;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] != {by["blob"]}) return refuse(m, "Set Binary", vr[k]);
        free(m->blob); m->blob = malloc(sizes[k] ? sizes[k] : 1); memcpy(m->blob, v[k], sizes[k]);
        m->blob_size = sizes[k];
    }}
    return fmi3OK;
}}
fmi3Status fmi3DoStep(fmi3Instance i, fmi3Float64 t, fmi3Float64 h, fmi3Boolean nsp, fmi3Boolean* ev,
    fmi3Boolean* term, fmi3Boolean* early, fmi3Float64* last) {{
    Inst *m = i;
    *ev = fmi3False; *term = fmi3False; *early = fmi3False; *last = t;
    if (t + h >= m->v[{by["discard_at"]}].f - 1e-9 * h) {{
        char msg[128]; snprintf(msg, sizeof msg, "step refused at t = %g (discard_at)", t);
        say(m, fmi3Discard, "logStatusDiscard", msg);
        return fmi3Discard;
    }}
    if (t + h >= m->v[{by["early_at"]}].f - 1e-9 * h) {{ *early = fmi3True; *last = t + h / 2; return fmi3OK; }}
    m->n++; m->t = t + h; update(m); *last = t + h;
    if (t + h >= m->v[{by["stop_at"]}].f - 1e-9 * h) *term = fmi3True;
    if (t + h >= m->v[{by["event_at"]}].f - 1e-9 * h) *ev = fmi3True;
    return fmi3OK;
}}
'''
        return head
    head = _COMMON + f'''#include "fmi2Functions.h"
enum {{ NVR = {n} }};
static const int TYPE_OF[NVR] = {{{type_of}}};
typedef struct {{ V v[NVR]; int64_t n; char *label; double t; int terminated; char *name; char text[128]; char tag[32];
                 const fmi2CallbackFunctions *cb; }} Inst;
static void say(Inst *m, fmi2Status s, const char *cat, const char *msg) {{
    if (m->cb && m->cb->logger) m->cb->logger(m->cb->componentEnvironment, m->name, s, cat, msg);
}}
static fmi2Status refuse(Inst *m, const char *what, fmi2ValueReference vr) {{
    char msg[128]; snprintf(msg, sizeof msg, "%s is not allowed for value reference %u", what, (unsigned)vr);
    say(m, fmi2Error, "logStatusError", msg); return fmi2Error;
}}
static void update(Inst *m) {{
    {update}
}}
const char* fmi2GetTypesPlatform(void) {{ return fmi2TypesPlatform; }}
const char* fmi2GetVersion(void) {{ return fmi2Version; }}
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cat[]) {{ return fmi2OK; }}
fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
    const fmi2CallbackFunctions* cb, fmi2Boolean vis, fmi2Boolean logOn) {{
    Inst *m = calloc(1, sizeof(Inst));
    m->cb = cb; m->name = strdup(name ? name : "");
    {starts}
    m->label = strdup("typed");
    return m;
}}
void fmi2FreeInstance(fmi2Component c) {{ Inst *m = c; if (!m) return; free(m->label); free(m->name); free(m); }}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean td, fmi2Real tol, fmi2Real t0, fmi2Boolean sd,
    fmi2Real t1) {{ ((Inst*)c)->t = t0; return fmi2OK; }}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) {{ return fmi2OK; }}
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {{ update(c); return fmi2OK; }}
fmi2Status fmi2Terminate(fmi2Component c) {{ return fmi2OK; }}
fmi2Status fmi2Reset(fmi2Component c) {{ return fmi2Error; }}
'''
    api = {"Real": ("fmi2Real", "f", [code["Real"]]),
           "Integer": ("fmi2Integer", "i", [code["Integer"], code["Enumeration"]]),
           "Boolean": ("fmi2Boolean", "b", [code["Boolean"]])}
    for t, (ctype, field, codes) in api.items():
        ok = " && ".join(f"TYPE_OF[vr[k]] != {c}" for c in codes)
        head += f'''fmi2Status fmi2Get{t}(fmi2Component c, const fmi2ValueReference vr[], size_t n, {ctype} v[]) {{
    Inst *m = c;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] >= NVR || ({ok})) return refuse(m, "Get {t}", vr[k]);
        v[k] = ({ctype})m->v[vr[k]].{field};
    }}
    return fmi2OK;
}}
fmi2Status fmi2Set{t}(fmi2Component c, const fmi2ValueReference vr[], size_t n, const {ctype} v[]) {{
    Inst *m = c;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] >= NVR || ({ok})) return refuse(m, "Set {t}", vr[k]);
        m->v[vr[k]].{field} = v[k];
    }}
    return fmi2OK;
}}
'''
    head += f'''fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) {{
    Inst *m = c;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] != {by["label"]} && vr[k] != {by["text"]} && vr[k] != {by["tag"]}) return refuse(m, "Get String", vr[k]);
        v[k] = vr[k] == {by["text"]} ? m->text : vr[k] == {by["tag"]} ? m->tag : m->label;
    }}
    return fmi2OK;
}}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) {{
    Inst *m = c;
    for (size_t k = 0; k < n; k++) {{
        if (vr[k] == {by["tag"]}) {{ snprintf(m->tag, sizeof m->tag, "%s", v[k]); continue; }}
        if (vr[k] != {by["label"]}) return refuse(m, "Set String", vr[k]);
        free(m->label); m->label = strdup(v[k]);
    }}
    return fmi2OK;
}}
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nsp) {{
    Inst *m = c;
    if (t + h >= m->v[{by["stop_at"]}].f - 1e-9 * h) {{ m->terminated = 1; return fmi2Discard; }}
    if (t + h >= m->v[{by["discard_at"]}].f - 1e-9 * h) {{
        char msg[128]; snprintf(msg, sizeof msg, "step refused at t = %g (discard_at)", t);
        say(m, fmi2Discard, "logStatusDiscard", msg);
        return fmi2Discard;
    }}
    m->n++; m->t = t + h; update(m);
    return fmi2OK;
}}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {{
    if (s != fmi2Terminated) return fmi2Discard;
    *value = ((Inst*)c)->terminated ? fmi2True : fmi2False; return fmi2OK;
}}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {{
    if (s != fmi2LastSuccessfulTime) return fmi2Discard;
    *value = ((Inst*)c)->t; return fmi2OK;
}}
'''
    return head


def build_typed(folder: Path, *, fmi: int = 3) -> Path:
    """Build typed2.fmu or typed3.fmu in `folder` (the module docstring's model); return its path."""
    import fmpy

    ident = f"typed{fmi}"
    variables = _variables(fmi)
    src = folder / ident
    shutil.rmtree(src, ignore_errors=True)
    headers = Path(fmpy.__file__).parent / "c-code"
    platform = fmpy.platform_tuple if fmi == 3 else fmpy.platform
    (src / "binaries" / platform).mkdir(parents=True)
    (src / "sources").mkdir()
    (src / "modelDescription.xml").write_text(_model_description(fmi, variables))
    code = _source(fmi, variables)
    header = (headers / f"fmi{fmi}FunctionTypes.h").read_text()
    c_file = src / "sources" / f"{ident}.c"
    c_file.write_text(code + "\n" + stubs(header, code, prefix=f"fmi{fmi}") + "\n")
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) is None:
        cc = "cc"
    subprocess.run([cc, "-O1", "-shared", "-fPIC", "-I", str(headers), "-o",
                    str(src / "binaries" / platform / f"{ident}.so"), str(c_file)], check=True)
    fmu = folder / f"{ident}.fmu"
    with zipfile.ZipFile(fmu, "w") as zf:
        for p in sorted(src.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(src).as_posix())
    return fmu
