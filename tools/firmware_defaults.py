"""Read every parameter's default value out of a crazyflie-firmware source tree.

The mock presents the firmware's parameters with the values a Crazyflie 2.1
boots with. The firmware's own definition of a default is the variable's
initial value (``paramGetDefault`` copies it from the data section; a
variable without an initialiser is zero), so this reads, for each
``PARAM_ADD*(TYPE, name, &address)`` of a group in the table, the
initialiser of ``address`` in its defining file, and evaluates it with the
macros of the Crazyflie 2.1 platform (``platform_defaults_cf2.h``, then
``platform_defaults.h``, the file itself, the other headers) and the Kconfig
defaults.

    python3 tools/firmware_defaults.py SRC_DIR > lhlink/mock/firmware_defaults.csv

``SRC_DIR`` is the firmware's ``src`` folder at the release the table
describes (``git archive 2026.08 src | tar -x``). What cannot be resolved is
written with an empty value and named on stderr; the mock serves 0 for it,
as the firmware does for a variable set only at run time.
"""
from __future__ import annotations

import csv
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOC = ROOT / "protocol" / "firmware_toc.csv"

_DEFINE = re.compile(r"^\s*#\s*define\s+(\w+)(?!\()\s+(.*?)\s*(?://.*)?$", re.M)
_PARAM = re.compile(r"PARAM_ADD\w*\s*\(\s*([^,]+?)\s*,\s*(\w+)\s*,\s*&?\s*\(?\s*([\w.\[\]]+)")
_GROUP = re.compile(r"PARAM_GROUP_START\s*\(\s*(\w+)\s*\)(.*?)PARAM_GROUP_STOP", re.S)


def strip_comments(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


def kconfig_defaults(src: Path) -> dict[str, str]:
    """CONFIG_X from every Kconfig's first ``default`` (y -> 1, n -> 0)."""
    out = {}
    for path in list(src.rglob("Kconfig")) + list(src.parent.glob("Kconfig")):
        block = None
        for line in path.read_text(errors="replace").splitlines():
            m = re.match(r"\s*(?:menu)?config\s+(\w+)", line)
            if m:
                block = m.group(1)
                continue
            m = re.match(r"\s*default\s+(\S+)(\s+if\s+.*)?$", line)
            if block and m and f"CONFIG_{block}" not in out and not m.group(2):
                value = m.group(1).strip('"')
                if value != "n":  # a bool option set to n is not defined at all
                    out[f"CONFIG_{block}"] = "1" if value == "y" else value
    return out


def defines(text: str) -> dict[str, str]:
    """``#define NAME value`` and enumeration constants (explicit or counted) of a file."""
    clean = strip_comments_keep_lines(text)
    found = {}
    for name, value in _DEFINE.findall(clean):
        found.setdefault(name, value.strip())
    for body in re.findall(r"\benum\b[^{;]*\{([^}]*)\}", clean):
        counter = -1
        for item in body.split(","):
            m = re.match(r"\s*(\w+)\s*(?:=\s*(.+?))?\s*$", item, re.S)
            if not m:
                continue
            if m.group(2):
                try:
                    counter = int(m.group(2), 0)
                except ValueError:
                    found.setdefault(m.group(1), m.group(2))
                    continue
            else:
                counter += 1
            found.setdefault(m.group(1), str(counter))
    return found


def strip_comments_keep_lines(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", lambda m: "\n" * m.group(0).count("\n"), text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)


BUILD = {"CRAZYFLIE_FW": "1", "CONFIG_PLATFORM_CF2": "1", "PLATFORM_CF2": "1"}
"""What the Crazyflie 2.1 build defines on the compiler's command line."""


class Macros:
    def __init__(self, src: Path):
        self.layers = [BUILD, defines((src / "platform/interface/platform_defaults_cf2.h").read_text()),
                       defines((src / "platform/interface/platform_defaults.h").read_text())]
        other = {}
        for path in sorted(src.rglob("*.h")):
            if "platform_defaults" in path.name:
                continue
            for k, v in defines(path.read_text(errors="replace")).items():
                other.setdefault(k, v)
        self.headers = other
        self.kconfig = kconfig_defaults(src)

    def lookup(self, name: str, local: dict[str, str]) -> str | None:
        for layer in (local, *self.layers, self.headers, self.kconfig):
            if name in layer:
                return layer[name]
        return None


_CONSTANTS = {"M_PI": math.pi, "M_PI_F": math.pi, "PI": math.pi, "true": 1, "false": 0,
              "UINT8_MAX": 255, "UINT16_MAX": 65535, "UINT32_MAX": 2 ** 32 - 1,
              "INT16_MAX": 32767, "INT8_MAX": 127, "NULL": 0, "M_1_PI": 1 / math.pi,
              "FLT_MAX": 3.4028234663852886e+38, "NAN": float("nan")}
_FUNCS = {"radians": math.radians, "degrees": math.degrees, "sqrtf": math.sqrt,
          "powf": math.pow, "tanf": math.tan, "sinf": math.sin, "cosf": math.cos,
          "fabsf": abs, "M2T": lambda x: x, "F2T": lambda x: 1000 / x, "DEG_TO_RAD": math.radians}


def evaluate(expr: str, macros: Macros, local: dict[str, str], depth: int = 0) -> float | None:
    if depth > 20:
        return None
    expr = expr.strip().rstrip(";").strip()
    expr = re.sub(r"\((?:const\s+)?(?:unsigned\s+)?(?:float|double|int|u?int\d+_t|bool|char)\s*\)", "", expr)
    expr = re.sub(r"(\d+\.?\d*(?:[eE][-+]?\d+)?)[fFuUlL]+\b", r"\1", expr)
    expr = re.sub(r"(\d+\.)(?![\d\w])", r"\g<1>0", expr)

    def resolve(m: re.Match) -> str:
        name = m.group(0)
        if name in _CONSTANTS:
            return repr(_CONSTANTS[name])
        if name in _FUNCS:
            return name
        if re.fullmatch(r"0[xX][0-9a-fA-F]+|\d+(\.\d*)?([eE][-+]?\d+)?", name):
            return name
        value = macros.lookup(name, local)
        if value is None:
            raise KeyError(name)
        inner = evaluate(value, macros, local, depth + 1)
        if inner is None:
            raise KeyError(name)
        return f"({inner!r})"

    try:
        text = re.sub(r"\b0[xX][0-9a-fA-F]+\b|\b[A-Za-z_]\w*\b|\b\d+(?:\.\d*)?(?:[eE][-+]?\d+)?\b",
                      resolve, expr)
        text = text.replace("&&", " and ").replace("||", " or ").replace("!", " not ") \
            .replace(" not =", "!=")
        value = eval(text, {"__builtins__": {}}, _FUNCS)  # noqa: S307 - our own macro text
    except (KeyError, SyntaxError, TypeError, ZeroDivisionError, NameError, ValueError):
        return None
    if isinstance(value, bool):
        return int(value)
    return value if isinstance(value, (int, float)) else None


def initialiser(code: str, var: str) -> str | None:
    """The initialiser text of ``var`` at file scope ("" when it has none, None if not found)."""
    pattern = re.compile(r"(?:^|[;}\n])\s*(?:static\s+|const\s+|volatile\s+)*"
                         r"(?:struct\s+\w+|enum\s+\w+|\w+)\s*\*?\s*\b" + re.escape(var) +
                         r"\b\s*(\[[^\]]*\])?\s*(=\s*|;)", re.M)
    for m in pattern.finditer(code):
        if m.group(2).startswith(";"):
            return ""
        start = m.end()
        depth, i = 0, start
        while i < len(code):
            c = code[i]
            if c in "{(":
                depth += 1
            elif c in "})":
                depth -= 1
            elif c in ";," and depth == 0:
                return code[start:i].strip()
            i += 1
    # one of several declarators: "static uint8_t a=1, b=2;"
    m = re.search(r",\s*" + re.escape(var) + r"\s*=\s*([^,;{]+)", code)
    return m.group(1).strip() if m else None


def field_of(init: str, path: list[str]) -> str | None:
    """The value of ``.a.b`` (or ``[i]``) inside a brace initialiser."""
    text = init.strip()
    for part in path:
        if not text.startswith("{"):
            return None
        body = text[1:text.rindex("}")]
        items = _split_top(body)
        found = None
        if part.isdigit():
            positional = [it for it in items if not it.strip().startswith(".")]
            if int(part) < len(positional):
                found = positional[int(part)]
        else:
            for it in items:
                m = re.match(r"\s*\.\s*" + re.escape(part) + r"\s*=\s*(.*)$", it, re.S)
                if m:
                    found = m.group(1)
                    break
                # nested designator, e.g. .pid.dt = DT
                m = re.match(r"\s*\.\s*" + re.escape(part) + r"\s*\.\s*(\w+)\s*=\s*(.*)$", it, re.S)
                if m:
                    found = "{." + m.group(1) + "=" + m.group(2) + "}"
        if found is None:
            return "0"  # a member not named in a designated initialiser is zero
        text = found.strip()
    return text


def _split_top(body: str) -> list[str]:
    items, depth, start = [], 0, 0
    for i, c in enumerate(body):
        if c in "{(":
            depth += 1
        elif c in "})":
            depth -= 1
        elif c == "," and depth == 0:
            items.append(body[start:i])
            start = i + 1
    if body[start:].strip():
        items.append(body[start:])
    return items


def preprocess(text: str, macros: Macros, local: dict[str, str]) -> str:
    """Keep the lines a Crazyflie 2.1 build compiles: ``#if``/``#ifdef``/``#elif``/``#else``."""
    out, stack = [], []  # per level: (this branch taken, some branch already taken)

    def defined(name):
        return macros.lookup(name, local) is not None

    def test(expr):
        expr = re.sub(r"defined\s*\(?\s*(\w+)\s*\)?", lambda m: "1" if defined(m.group(1)) else "0",
                      expr)
        expr = re.sub(r"\b[A-Za-z_]\w*\b", lambda m: m.group(0) if defined(m.group(0)) else "0", expr)
        return bool(evaluate(expr, macros, local) or 0)

    for line in text.splitlines():
        m = re.match(r"\s*#\s*(if|ifdef|ifndef|elif|else|endif)\b(.*)", line)
        active = all(taken for taken, _ in stack)
        if not m:
            out.append(line if active else "")
            continue
        kind, rest = m.group(1), m.group(2).strip()
        if kind in ("if", "ifdef", "ifndef"):
            cond = test(rest) if kind == "if" else defined(rest.split()[0]) == (kind == "ifdef")
            stack.append((cond, cond))
        elif kind == "elif" and stack:
            _, done = stack.pop()
            cond = not done and test(rest)
            stack.append((cond, done or cond))
        elif kind == "else" and stack:
            _, done = stack.pop()
            stack.append((not done, True))
        elif kind == "endif" and stack:
            stack.pop()
        out.append("")
    return "\n".join(out)


def main() -> int:
    src = Path(sys.argv[1])
    macros = Macros(src)
    rows = [r for r in csv.DictReader(TOC.open()) if r["kind"] == "param"]
    files: dict[str, tuple[str, dict]] = {}
    out = csv.writer(sys.stdout, lineterminator="\n")
    out.writerow(["group", "name", "default"])
    unresolved = []
    for r in rows:
        if r["source"] not in files:
            raw = (src / r["source"]).read_text(errors="replace") if (src / r["source"]).exists() \
                else ""
            local = defines(raw)
            files[r["source"]] = (strip_comments(preprocess(raw, macros, local)), local)
        code, local = files[r["source"]]
        value = None
        for group, body in _GROUP.findall(code):
            if group != r["group"]:
                continue
            for _, name, address in _PARAM.findall(body):
                if name != r["name"]:
                    continue
                parts = re.split(r"\.|\[|\]", address)
                parts = [p for p in parts if p]
                init = initialiser(code, parts[0])
                if init == "":
                    value = 0
                elif init is not None:
                    text = field_of(init, parts[1:]) if len(parts) > 1 else init
                    value = evaluate(text, macros, local) if text is not None else None
        if value is None:
            unresolved.append(f"{r['group']}.{r['name']}")
        out.writerow([r["group"], r["name"], "" if value is None else repr(value)])
    print(f"{len(rows) - len(unresolved)} of {len(rows)} defaults resolved; unresolved: "
          f"{', '.join(unresolved)}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
