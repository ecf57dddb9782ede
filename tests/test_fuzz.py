"""Property-based fuzzing of every loader: a document either loads or is refused with an InputError.

Each loader is fed mutations of the shipped valid files (keys deleted or renamed, values
replaced by wrong types, NaN, infinities, huge, tiny, negative or scaled numbers), byte-level
damage (truncation, random bytes, non-UTF-8), random TOML or JSON documents from a recursive
strategy, and random or damaged CSV rows. Anything but :class:`InputError` escaping a loader
is a bug: a traceback where the user should get ``FILE: FIELD: PROBLEM``.

The number of examples comes from the Hypothesis profile (``tests/conftest.py``): ``ci``
(derandomized, the default) or ``nightly`` (``python benchmarks/fuzz.py``).
"""

from __future__ import annotations

import copy
import csv
import io
import json
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightsim.errors import InputError
from flightsim.estimation.noise import load_noise
from flightsim.estimation.trackfile import read_measurements, read_object_measurements
from flightsim.flight.steptest import load_plan
from flightsim.identification.data import records_from
from flightsim.identification.model import load_model
from flightsim.identification.plan import load_identification_plan
from flightsim.io.csvdata import finite_columns, read_csv
from flightsim.io.fields import Table, load_json, load_toml, validate_origin
from flightsim.mission.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
# Function-scoped fixtures are not reset between examples; every example rewrites its file.
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")
FUZZ = settings(suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                       HealthCheck.data_too_large, HealthCheck.filter_too_much])


# --- a TOML writer (the standard library only reads TOML) ----------------------------------

def _key(k: str) -> str:
    return json.dumps(str(k), ensure_ascii=False)


def _inline(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        r = repr(v)
        return r if any(c in r for c in ".en") else r + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, list):
        return "[" + ", ".join(_inline(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_inline(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def _is_aot(v) -> bool:
    return isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v)


def to_toml(doc: dict, prefix: tuple = ()) -> str:
    """TOML text of ``doc``: scalars first, then sub-tables and arrays of tables."""
    lines = [f"{_key(k)} = {_inline(v)}" for k, v in doc.items() if not isinstance(v, dict) and not _is_aot(v)]
    for k, v in doc.items():
        path = prefix + (k,)
        head = ".".join(_key(p) for p in path)
        if isinstance(v, dict):
            lines.append(f"[{head}]")
            lines.append(to_toml(v, path))
        elif _is_aot(v):
            for item in v:
                lines.append(f"[[{head}]]")
                lines.append(to_toml(item, path))
    return "\n".join(lines) + "\n"


def test_the_toml_writer_round_trips_the_shipped_files():
    for p in ("scenarios/paper-case-1.toml", "identification/plans/uav.toml", "identification/plans/uav-steptest.toml"):
        doc = tomllib.loads((ROOT / p).read_text())
        assert tomllib.loads(to_toml(doc)) == doc


# --- strategies --------------------------------------------------------------------------

SPECIAL_NUMBERS = [0, -1, 1, 0.0, -0.0, 1e-300, 5e-324, -1e-9, 1e-9, 1e6, -1e6, 1e12, 1e308, -1e308, 2**63 - 1,
                   -2**63, 10**30, 10**400, -10**400, math.nan, math.inf, -math.inf, 360.0, 361.0, -181.0, 90.0, 95.0]
SPECIAL_STRINGS = ["", " ", "jsbsim:", "jsbsim:c172p", "jsbsim:nope", "uav", "c172p", "identification/uav.json",
                   "identification/target.json", "identification/obstacle-truth.json", "identification/plans",
                   "/", ".", "..", "/dev/null", "nan", "1.0", "\u00e9t\u00e9", "a" * 300]
text = st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=12)
numbers = st.one_of(st.sampled_from(SPECIAL_NUMBERS), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(min_value=-2**70, max_value=2**70))
scalars = st.one_of(numbers, st.booleans(), text, st.sampled_from(SPECIAL_STRINGS))
keys = st.one_of(st.sampled_from(["id", "name", "t_s", "speed_mps", "z_m", "num", "den", "ts_s", "format",
                                  "channels", "speed", "heading", "altitude", "uav", "target", "obstacle",
                                  "setpoint", "initial", "step", "estimation", "validation", "noise"]), text)
values = st.one_of(st.sampled_from(SPECIAL_NUMBERS + SPECIAL_STRINGS),
                   st.recursive(scalars,
                                lambda c: st.one_of(st.lists(c, max_size=4), st.dictionaries(keys, c, max_size=4)),
                                max_leaves=12))
random_tables = st.dictionaries(keys, values, max_size=8)
SCALES = [-1.0, 0.0, 1e-12, 1e-3, 0.5, 1.5, 10.0, 1e3, 1e9, 1e300]


def _nodes(doc, path=()):
    yield path
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _nodes(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from _nodes(v, path + (i,))


def _at(doc, path):
    for p in path:
        doc = doc[p]
    return doc


@st.composite
def mutated_doc(draw, base: dict) -> dict:
    """``base`` with one to four structural edits at random places."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 4]))):
        paths = [p for p in _nodes(doc) if p]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent, last = _at(doc, path[:-1]), path[-1]
        old = parent[last]
        op = draw(st.sampled_from(["delete", "rename", "replace", "scale", "scale", "special", "special", "duplicate"]))
        if op == "delete":
            del parent[last]
        elif op == "rename" and isinstance(parent, dict):
            new = draw(st.one_of(keys, st.just(str(last)[:-1]), st.just(str(last) + "s")))
            parent[new] = parent.pop(last)
        elif op == "special" and isinstance(old, (int, float)) and not isinstance(old, bool):
            parent[last] = draw(st.sampled_from(SPECIAL_NUMBERS))
        elif op == "scale" and isinstance(old, (int, float)) and not isinstance(old, bool):
            scale, shift = draw(st.sampled_from(SCALES)), draw(st.sampled_from([0.0, 0.0, 1.0, -1e3]))
            try:
                parent[last] = old * scale + shift
            except OverflowError:  # an integer beyond the float range, from an earlier edit
                parent[last] = math.inf
        elif op == "duplicate" and isinstance(parent, list):
            parent.append(copy.deepcopy(old))
        else:
            parent[last] = draw(values)
    return doc


@st.composite
def mutated_bytes(draw, base: bytes) -> bytes:
    """``base`` damaged at the byte level: truncated, spliced with random or non-UTF-8 bytes, lines shuffled."""
    op = draw(st.sampled_from(["truncate", "insert", "replace", "delete", "random", "nonutf8", "lines"]))
    n = len(base)
    i = draw(st.integers(0, n))
    if op == "truncate":
        return base[:i]
    if op == "insert":
        return base[:i] + draw(st.binary(max_size=16)) + base[i:]
    if op == "replace":
        j = draw(st.integers(i, min(n, i + 32)))
        return base[:i] + draw(st.binary(max_size=16)) + base[j:]
    if op == "delete":
        j = draw(st.integers(i, min(n, i + 64)))
        return base[:i] + base[j:]
    if op == "random":
        return draw(st.binary(max_size=256))
    if op == "nonutf8":
        bad = draw(st.sampled_from([b"\xff", b"\xfe\xff", b"\xc3\x28", b"\x80", b"\xed\xa0\x80"]))
        return base[:i] + bad + base[i:]
    lines = base.split(b"\n")
    k = draw(st.integers(0, max(0, len(lines) - 1)))
    action = draw(st.sampled_from(["dup", "drop", "swap"]))
    if action == "dup":
        lines.insert(k, lines[k])
    elif action == "drop":
        del lines[k]
    else:
        j = draw(st.integers(0, max(0, len(lines) - 1)))
        lines[k], lines[j] = lines[j], lines[k]
    return b"\n".join(lines)


def toml_documents(base_path: str):
    raw = (ROOT / base_path).read_bytes()
    base = tomllib.loads(raw.decode())
    return st.one_of(
        mutated_doc(base).map(lambda d: to_toml(d).encode()),
        mutated_doc(base).map(lambda d: to_toml(d).encode()),
        mutated_bytes(raw),
        random_tables.map(lambda d: to_toml(d).encode()),
    )


def json_documents(base_path: str):
    raw = (ROOT / base_path).read_bytes()
    base = json.loads(raw)
    return st.one_of(
        mutated_doc(base).map(lambda d: json.dumps(d).encode()),
        mutated_doc(base).map(lambda d: json.dumps(d).encode()),
        mutated_bytes(raw),
        values.map(lambda d: json.dumps(d).encode()),
        random_tables.map(lambda d: json.dumps(d).encode()),
    )


CELLS = st.one_of(st.sampled_from(["", "nan", "inf", "-inf", "NaN", "1e400", "-1e400", "abc", "0", "-0", "1e-320",
                                   "1,2", '"', "  3 ", "\x00", "True", "1e300", "-1e300", "1e12",
                                   "4e9", "99999999999", "1" * 400, "-2.0", "2.000001"]),
                  st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**6, 10**6).map(str), text)


def _csv_text(rows: list[list[str]]) -> bytes:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue().encode("utf-8", "surrogatepass")


@st.composite
def mutated_csv(draw, header: list[str], rows: list[list[str]]) -> bytes:
    """A valid CSV with cells, rows or columns changed, or random rows under a real or damaged header."""
    hdr, body = list(header), [list(r) for r in rows]
    for _ in range(draw(st.sampled_from([1, 1, 1, 2, 4]))):
        op = draw(st.sampled_from(["cell", "cell", "drop_col", "rename_col", "drop_row", "dup_row", "swap_rows",
                                   "short_row", "long_row", "random_rows", "empty", "time_jump"]))
        if op == "cell" and body:
            r = draw(st.integers(0, len(body) - 1))
            c = draw(st.integers(0, len(body[r]) - 1)) if body[r] else 0
            if body[r]:
                body[r][c] = draw(CELLS)
        elif op in ("drop_col", "rename_col") and hdr:
            c = draw(st.integers(0, len(hdr) - 1))
            if op == "drop_col":
                del hdr[c]
                for r in body:
                    if c < len(r):
                        del r[c]
            else:
                hdr[c] = draw(st.one_of(st.sampled_from(header), text))
        elif op == "drop_row" and body:
            del body[draw(st.integers(0, len(body) - 1))]
        elif op == "dup_row" and body:
            i = draw(st.integers(0, len(body) - 1))
            body.insert(i, list(body[i]))
        elif op == "swap_rows" and len(body) > 1:
            i, j = draw(st.integers(0, len(body) - 1)), draw(st.integers(0, len(body) - 1))
            body[i], body[j] = body[j], body[i]
        elif op == "short_row" and body:
            i = draw(st.integers(0, len(body) - 1))
            body[i] = body[i][:draw(st.integers(0, len(body[i])))]
        elif op == "long_row" and body:
            body[draw(st.integers(0, len(body) - 1))].append(draw(CELLS))
        elif op == "time_jump" and body:
            # a last row far in time (or at a bad one): the time column is the first of every format here
            tcol = hdr.index("t_s") if "t_s" in hdr else 0
            row = list(body[-1])
            if tcol < len(row):
                row[tcol] = draw(st.one_of(st.sampled_from(["1e12", "4e9", "1e300", "99999999998", "-2.0", "2.000001",
                                                             "nan", ""]), CELLS))
            body.append(row)
        elif op == "random_rows":
            body = draw(st.lists(st.lists(CELLS, max_size=len(hdr) + 2), max_size=12))
        elif op == "empty":
            body = []
    return _csv_text([hdr] + body)


def csv_documents(header: list[str], rows: list[list[str]]):
    valid = _csv_text([header] + rows)
    return st.one_of(mutated_csv(header, rows), mutated_csv(header, rows), mutated_bytes(valid))


# --- the loaders ------------------------------------------------------------------------

def _loads_or_input_error(fn, *args, **kwargs) -> None:
    try:
        fn(*args, **kwargs)
    except InputError as exc:
        assert "\n" not in str(exc), str(exc)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


# The paper's case 1 with every optional table: an origin, the planner's weights, an obstacle's noise.
SCENARIO_EXTRA = """
[origin]
lat_deg = 46.78
lon_deg = -71.27
alt_m = 50.0

[obstacle.noise]
setpoint_speed_mps = 0.3
max_gap_s = 20.0
gate_open_after = 3
"""
SCENARIO_PLANNER = ("h_c = 5\nh_p = 10\nlambda_speed_per_mps2 = 2.0\nlambda_heading_per_rad2 = 50.0\n"
                    "lambda_z_per_m2 = 0.2\n"
                    "k1 = 10.0\nk2 = 1.0\ndr_speed_mps = 2.0\ndr_heading_deg = 30.0\ndr_z_m = 10.0\n")


def _scenario_documents():
    full = (ROOT / "scenarios/paper-case-1.toml").read_text().replace("[planner]\n", "[planner]\n" + SCENARIO_PLANNER)
    raw = (full + SCENARIO_EXTRA).encode()
    base = tomllib.loads(raw.decode())
    return st.one_of(toml_documents("scenarios/paper-case-1.toml"),
                     mutated_doc(base).map(lambda d: to_toml(d).encode()),
                     mutated_doc(base).map(lambda d: to_toml(d).encode()), mutated_bytes(raw))


@FUZZ
@given(doc=_scenario_documents())
def test_scenario_loader(folder, doc):
    p = folder / "scenario.toml"
    p.write_bytes(doc)
    _loads_or_input_error(load_scenario, p)


@FUZZ
@given(doc=json_documents("identification/target.json"), ts_s=st.sampled_from([2.0, 0.5, None]))
def test_model_loader_continuous(folder, doc, ts_s):
    p = folder / "model.json"
    p.write_bytes(doc)
    _loads_or_input_error(load_model, p, ts_s=ts_s)


@FUZZ
@given(doc=json_documents("identification/uav.json"), ts_s=st.sampled_from([2.0, None]))
def test_model_loader_discrete(folder, doc, ts_s):
    p = folder / "model.json"
    p.write_bytes(doc)
    _loads_or_input_error(load_model, p, ts_s=ts_s)


@FUZZ
@given(doc=toml_documents("identification/plans/uav-steptest.toml"))
def test_steptest_plan_loader(folder, doc):
    p = folder / "plan.toml"
    p.write_bytes(doc)
    _loads_or_input_error(load_plan, p)


@FUZZ
@given(doc=toml_documents("identification/plans/uav.toml"))
def test_identification_plan_loader(folder, doc):
    p = folder / "idplan.toml"
    p.write_bytes(doc)
    _loads_or_input_error(load_identification_plan, p)


NOISE_BASE = (
    "[noise]\nsetpoint_speed_mps = 0.3\nsetpoint_heading_deg = 4.0\nsetpoint_z_m = 1.0\nloop_speed_mps = 0.3\n"
    "loop_heading_deg = 1.5\nloop_z_m = 0.5\nlinearization_m = 0.5\nmeasurement_m = 5.0\ngate_probability = 0.9999\n"
    "gate_open_after = 3\nreopen_inflation = 25.0\nmax_gap_s = 20.0\nmaneuver_probability = 0.99\n"
    "maneuver_fading = 0.5\nmaneuver_inflation = 9.0\naccel_allowance_mps2 = 1.0\n")


@FUZZ
@given(doc=st.one_of(mutated_doc(tomllib.loads(NOISE_BASE)).map(lambda d: to_toml(d).encode()),
                     mutated_doc(tomllib.loads(NOISE_BASE)["noise"]).map(lambda d: to_toml(d).encode()),
                     mutated_bytes(NOISE_BASE.encode()), random_tables.map(lambda d: to_toml(d).encode())))
def test_noise_loader(folder, doc):
    p = folder / "noise.toml"
    p.write_bytes(doc)
    _loads_or_input_error(load_noise, p)


def _track_rows(columns: tuple[str, ...], n: int = 12, objects: tuple[str, ...] = ("",)) -> list[list[str]]:
    rows = []
    for k in range(n):
        for j, oid in enumerate(objects):
            vals = {"uav_id": "uav1", "object_id": oid, "t_s": f"{2.0 * k:.3f}", "x_m": f"{100.0 + 10.0 * k:.3f}",
                    "y_m": f"{50.0 * j + 1.0 * k:.3f}", "z_m": "-400.0", "sigma_x_m": "2.0", "sigma_y_m": "2.0",
                    "sigma_z_m": "2.0", "heading_deg": "5.7", "sigma_heading_deg": "3.0"}
            rows.append([vals[c] for c in columns])
    return rows


TRACK_PLAIN = ("t_s", "x_m", "y_m", "z_m")
TRACK_FULL = TRACK_PLAIN + ("sigma_x_m", "sigma_y_m", "sigma_z_m", "heading_deg", "sigma_heading_deg")
TRACK_RUN = ("uav_id", "object_id") + TRACK_PLAIN + ("sigma_x_m", "sigma_y_m", "sigma_z_m")


@FUZZ
@given(doc=st.one_of(csv_documents(list(TRACK_PLAIN), _track_rows(TRACK_PLAIN)),
                     csv_documents(list(TRACK_FULL), _track_rows(TRACK_FULL)),
                     csv_documents(list(TRACK_RUN), _track_rows(TRACK_RUN, objects=("target", "obstacle")))),
       ts_s=st.sampled_from([2.0, 0.5]), sigma=st.sampled_from([5.0, 0.1]))
def test_track_csv_reader(folder, doc, ts_s, sigma):
    p = folder / "track.csv"
    p.write_bytes(doc)
    _loads_or_input_error(read_measurements, p, ts_s, sigma)
    _loads_or_input_error(read_object_measurements, p, ts_s, sigma)
    _loads_or_input_error(read_object_measurements, p, ts_s, sigma, object_id="target")


def _steptest_sample(n_rows: int = 120) -> tuple[list[str], list[list[str]]]:
    rows = list(csv.reader((ROOT / "identification/data/uav/uav-val-trim.csv").open()))
    return rows[0], rows[1:1 + n_rows]


STEP_HEADER, STEP_ROWS = _steptest_sample()


@FUZZ
@given(doc=csv_documents(STEP_HEADER, STEP_ROWS),
       ts_s=st.sampled_from([2.0, 2.0, 0.2, 0.05, 0.0, -1.0, math.nan, math.inf, 1e-300, 1e300]))
def test_steptest_csv_reader(folder, doc, ts_s):
    p = folder / "steptest.csv"
    p.write_bytes(doc)
    _loads_or_input_error(records_from, [p], ts_s)


@FUZZ
@given(doc=st.one_of(csv_documents(list(TRACK_FULL), _track_rows(TRACK_FULL)),
                     st.binary(max_size=200)))
def test_generic_csv_reader(folder, doc):
    p = folder / "generic.csv"
    p.write_bytes(doc)

    def read():
        d = read_csv(p, TRACK_PLAIN, "a test CSV")
        finite_columns(d, TRACK_PLAIN, str(p))

    _loads_or_input_error(read)


@FUZZ
@given(doc=st.one_of(random_tables.map(lambda d: to_toml(d).encode()),
                     random_tables.map(lambda d: json.dumps(d).encode()),
                     st.binary(max_size=200), st.just(b"a = " + b"[" * 5000 + b"]" * 5000),
                     st.just(b"[" * 100000 + b"]" * 100000), st.just(b'{"a": ' + b"1" * 5000 + b"}"),
                     st.just(b"a = " + b"7" * 5000)),
       key=keys)
def test_strict_table_readers(folder, doc, key):
    """The generic readers under every typed accessor: only InputError, whatever the document."""
    p = folder / "doc.txt"
    p.write_bytes(doc)
    for loader in (load_toml, load_json):
        try:
            data = loader(p)
        except InputError:
            continue
        t = Table(data, str(p))
        for read in (lambda t=t: t.number(key, min=0.0, max=10.0), lambda t=t: t.integer(key, min=0, max=10),
                     lambda t=t: t.string(key), lambda t=t: t.boolean(key), lambda t=t: t.numbers(key),
                     lambda t=t: t.mapping(key), lambda t=t: t.table(key), lambda t=t: t.tables(key), t.done):
            _loads_or_input_error(read)


@FUZZ
@given(origin=st.tuples(values, values, values))
def test_origin_validation(origin):
    """Any three values: a valid origin or an InputError (the scenario's [origin] and export --origin)."""
    try:
        lat, lon, alt = validate_origin(*origin, "fuzz")
    except InputError as exc:
        assert "\n" not in str(exc)
    else:
        assert -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and -500.0 <= alt <= 10000.0


CAMPAIGN_BASE = """
name = "fuzz"
seed = 2008
replicates = 2
seed_scope = "replicate"
scenarios = ["scenarios/paper-case-1.toml"]

[[sweep]]
path = "measurement.sigma_m"
values = [2.0, 5.0]
"""


def _campaign_runs(doc: bytes) -> int:
    """How many scenarios a campaign document expands to (0 if it does not parse)."""
    try:
        d = tomllib.loads(doc.decode())
    except (ValueError, RecursionError):
        return 0
    n = d.get("replicates", 1)
    n = n if isinstance(n, int) and not isinstance(n, bool) else 1
    scen = d.get("scenarios")
    n *= max(1, len(scen) if isinstance(scen, list) else 1)
    sweeps = d.get("sweep")
    for sw in sweeps if isinstance(sweeps, list) else []:
        vals = sw.get("values") if isinstance(sw, dict) else None
        n *= max(1, len(vals) if isinstance(vals, list) else 1)
    return n


@FUZZ
@given(doc=st.one_of(mutated_doc(tomllib.loads(CAMPAIGN_BASE)).map(lambda d: to_toml(d).encode()),
                     mutated_bytes(CAMPAIGN_BASE.encode())))
def test_campaign_loader(folder, doc):
    """Campaign files (flightsim.study.campaign), kept to small expansions: the loader validates every run."""
    from hypothesis import assume

    from flightsim.study.campaign import load_campaign

    assume(_campaign_runs(doc) <= 16)  # a million replicates is a valid campaign, not a fuzz case
    p = folder / "campaign.toml"
    p.write_bytes(doc)
    _loads_or_input_error(load_campaign, p)
