"""What a campaign runs: the campaign file (YAML) or its one-line form, validated, and its expansion into runs.

A campaign file is a mapping (examples in params/campaigns/; docs/campaigns.md)::

    name: robustness                # optional (default: the file's stem)
    kind: study                     # study: the in-process closed loop; flight: a lockstep companion flight;
                                    # firmware: a real-time flight against a real PX4 SIH instance
    seeds: 1-100                    # a range A-B, a list 1,3,5, or one seed
    configs: [kf_sat, kf_sta]       # study configurations (flight: the kf ones)
    wind: [none, "gust:4"]          # none | constant[:SPEED] | gust[:SPEED] | turbulence[:INTENSITY], m/s
    mass_scale: [0.8, 1.0, 1.2]     # true mass / the controller's (study only)
    noise_scale: [1.0, 2.0]         # factor on every sensor sigma
    link: [none, {latency_s: 0.02, jitter_s: 0.01, loss: 0.1}]   # flights only: link faults (below)
    duration_s: 12.0                # optional: mission time flown [s] (default: the profile's)
    profile: paper                  # optional: mission profile (default: mission.default)
    set: ["controller.axes.altitude.k=2.5"]   # optional: --set overrides applied to every run
    batch: 8                        # optional: runs per Dask task (default: chosen from the size)

Every list may also be a single value. The scenarios are the product of configs, wind, mass_scale,
noise_scale and link; each is run on every seed.

A ``link`` entry (flights only) is ``none`` (the lockstep flight), ``virtual`` (the paced SITL on a virtual
clock, :mod:`sitl.virtual_time`, without faults) or link faults, which fly on that virtual clock: a mapping
(or its text ``latency_s=0.02,jitter_s=0.01,loss=0.1``) of ``latency_s`` (the mean one-way delay, each way
[s]), ``jitter_s`` (the delay spread: uniform within latency +- jitter [s], at most the latency), ``loss``
(the probability that a datagram is lost, each way) and ``outage`` (``[start_s, duration_s]``: nothing gets
through either way from ``start_s`` of simulated time for ``duration_s``). Errors are :class:`CampaignError`, whose one line names the file, the
key and what was expected, as the params' errors do.

A run's spec is a plain JSON-able dict (:func:`expand`); its key (:func:`run_key`) hashes the spec, the
effective params and the code version, so a rerun recognises the runs already in the results table.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Campaign", "CampaignError", "KINDS", "load_campaign", "campaign_from_options", "expand", "run_key",
           "wind_overrides", "parse_wind", "scenario_name", "SPEC_FIELDS", "parse_list", "parse_link",
           "link_overrides", "link_has_outage"]

KINDS = ("study", "flight", "firmware")
WIND_KINDS = ("none", "constant", "gust", "turbulence")
#: the configurations a lockstep companion flight can fly (the companion's estimator is a Kalman filter)
FLIGHT_CONFIGS = ("kf_sign", "kf_sat", "kf_sta")
_KEYS = ("name", "kind", "seeds", "configs", "wind", "mass_scale", "noise_scale", "link", "duration_s", "profile",
         "set", "batch")
#: the fields of a run's spec, in column order (the results table's ``spec.*`` columns)
SPEC_FIELDS = ("kind", "config", "seed", "wind", "mass_scale", "noise_scale", "link", "duration_s", "profile",
               "set")
#: a link entry's fault keys, in their canonical order
LINK_KEYS = ("latency_s", "jitter_s", "loss", "outage")


class CampaignError(ValueError):
    """A bad campaign file or option: the message names the file (or option), the key and what was expected."""


@dataclass(frozen=True)
class Campaign:
    """A validated campaign (module docstring); ``source`` says where it came from (a path or 'command line')."""

    name: str
    kind: str
    seeds: tuple[int, ...]
    configs: tuple[str, ...] = ("kf_sat",)
    wind: tuple[str, ...] = ("none",)
    mass_scale: tuple[float, ...] = (1.0,)
    noise_scale: tuple[float, ...] = (1.0,)
    link: tuple[str, ...] = ("none",)
    duration_s: float | None = None
    profile: str | None = None
    set: tuple[str, ...] = ()
    batch: int | None = None
    source: str = "command line"
    extra: dict = field(default_factory=dict)

    @property
    def n_runs(self) -> int:
        """Runs in the campaign (scenarios x seeds)."""
        return (len(self.configs) * len(self.wind) * len(self.mass_scale) * len(self.noise_scale)
                * len(self.link) * len(self.seeds))


def _got(v: Any) -> str:
    return f"got {v!r} ({type(v).__name__})"


def parse_wind(text: str) -> tuple[str, float | None]:
    """'gust:4' -> ('gust', 4.0); 'none' -> ('none', None). ValueError saying what was expected."""
    kind, colon, value = str(text).strip().partition(":")
    kind = kind.strip()
    expected = "none, constant[:SPEED], gust[:SPEED] or turbulence[:INTENSITY] (m/s, >= 0)"
    if kind not in WIND_KINDS or (kind == "none" and colon):
        raise ValueError(f"expected {expected}")
    if not colon:
        return kind, None
    try:
        v = float(value)
    except ValueError:
        raise ValueError(f"expected {expected}") from None
    if not (math.isfinite(v) and 0 <= v <= 100):
        raise ValueError(f"expected {expected}; the speed must be within [0, 100] m/s")
    return kind, v


def wind_overrides(text: str) -> list[str]:
    """The ``--set`` overrides of one wind entry: the kind, and the speed if given. A constant wind and a gust
    blow towards the north-east (the params' gust direction), at SPEED m/s; turbulence's INTENSITY is the
    Dryden sigma of the horizontal components (``sim.wind.turbulence_intensity_m_s``)."""
    kind, v = parse_wind(text)
    out = [f"sim.wind.kind={kind}"]
    if v is not None:
        c = v / math.sqrt(2.0)
        if kind == "constant":
            out.append(f"sim.wind.mean_ned_m_s=[{c!r}, {c!r}, 0.0]")
        elif kind == "gust":
            out.append(f"sim.wind.gust_peak_ned_m_s=[{c!r}, {c!r}, 0.0]")
        else:
            out.append(f"sim.wind.turbulence_intensity_m_s={v!r}")
    return out


_LINK_EXPECTED = ("none, virtual, or link faults: a mapping or text "
                  "'latency_s=S,jitter_s=S,loss=P,outage=START:DURATION' (any of them; s; loss within [0, 0.99]; "
                  "jitter <= latency <= 10 s)")


def parse_link(entry: Any) -> str:
    """A link entry (a campaign file's mapping or its text) in its canonical text: 'none', 'virtual', or the
    faults given, in :data:`LINK_KEYS` order, e.g. 'latency_s=0.02,jitter_s=0.01,loss=0.1' (outage as
    'outage=8.0:1.5'). ValueError saying what was expected."""
    if isinstance(entry, str) and entry.strip() in ("none", "virtual"):
        return entry.strip()
    if isinstance(entry, str):
        d: dict[str, Any] = {}
        for part in entry.split(","):
            k, eq, v = part.strip().partition("=")
            if not eq or k.strip() in d:
                raise ValueError(f"expected {_LINK_EXPECTED}")
            d[k.strip()] = [x for x in v.split(":")] if k.strip() == "outage" else v
        entry = d
    if not isinstance(entry, dict) or not entry or any(k not in LINK_KEYS for k in entry):
        raise ValueError(f"expected {_LINK_EXPECTED}")

    def num(v, lo, hi):
        try:
            x = float(v) if not isinstance(v, bool) else math.nan
        except (TypeError, ValueError):
            x = math.nan
        if not (math.isfinite(x) and lo <= x <= hi):
            raise ValueError(f"expected {_LINK_EXPECTED}")
        return x

    vals: dict[str, Any] = {}
    for k in LINK_KEYS:
        if k not in entry:
            continue
        if k == "outage":
            o = entry[k].split(":") if isinstance(entry[k], str) else entry[k]
            if not isinstance(o, (list, tuple)) or len(o) != 2:
                raise ValueError(f"expected {_LINK_EXPECTED}")
            vals[k] = (num(o[0], 0.0, 600.0), num(o[1], 0.0, 600.0))
        elif k == "loss":
            vals[k] = num(entry[k], 0.0, 0.99)
        else:
            vals[k] = num(entry[k], 0.0, 10.0)
    if vals.get("jitter_s", 0.0) > vals.get("latency_s", 0.0):
        raise ValueError(f"expected {_LINK_EXPECTED}; the jitter spreads the delay around the latency, so it "
                         "cannot exceed it")
    return ",".join(f"{k}={v[0]!r}:{v[1]!r}" if k == "outage" else f"{k}={v!r}" for k, v in vals.items())


def _link_values(text: str) -> dict:
    out: dict[str, Any] = {}
    if text in ("none", "virtual"):
        return out
    for part in text.split(","):
        k, _, v = part.partition("=")
        out[k] = tuple(float(x) for x in v.split(":")) if k == "outage" else float(v)
    return out


def link_overrides(text: str) -> list[str]:
    """The ``--set`` overrides of the SITL's link faults (``sitl.faults.*``) for a canonical link entry
    (:func:`parse_link`): the delay uniform in [latency - jitter, latency + jitter], the loss each way, the
    outage as the SITL's blackout window (simulated time)."""
    v = _link_values(text)
    out = []
    lat, jit = v.get("latency_s", 0.0), v.get("jitter_s", 0.0)
    if lat or jit:
        out += [f"sitl.faults.latency_s={lat - jit!r}", f"sitl.faults.jitter_s={2 * jit!r}"]
    if v.get("loss"):
        out += [f"sitl.faults.uplink_loss={v['loss']!r}", f"sitl.faults.downlink_loss={v['loss']!r}"]
    if "outage" in v:
        out += [f"sitl.faults.blackout_start_s={v['outage'][0]!r}",
                f"sitl.faults.blackout_duration_s={v['outage'][1]!r}"]
    return out


def link_has_outage(text: str | None) -> bool:
    """Whether a canonical link entry has an outage of non-zero length (a failsafe is then called for)."""
    return bool(text) and _link_values(text).get("outage", (0.0, 0.0))[1] > 0


def parse_list(text: str, what: str) -> list[float]:
    """'0.8,1.0,1.2' -> [0.8, 1.0, 1.2] (the one-line form's lists); ValueError naming ``what``."""
    try:
        out = [float(x) for x in str(text).split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what} {text!r}: expected comma-separated numbers, e.g. 0.8,1.0,1.2") from None
    if not out:
        raise ValueError(f"{what} {text!r}: expected comma-separated numbers, e.g. 0.8,1.0,1.2")
    return out


class _Check:
    """Validation with the params' message form: ``SOURCE: key 'campaign.KEY': expected ..., got ...``."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, key: str, msg: str):
        raise CampaignError(f"{self.source}: key 'campaign.{key}': {msg}")

    def as_list(self, key: str, v: Any) -> list:
        if isinstance(v, (list, tuple)):
            if not v:
                self.fail(key, "expected a value or a non-empty list, got an empty list")
            return list(v)
        return [v]

    def numbers(self, key: str, v: Any, lo: float, hi: float, unit: str = "") -> tuple[float, ...]:
        out = []
        for i, x in enumerate(self.as_list(key, v)):
            k = key if not isinstance(v, (list, tuple)) else f"{key}[{i}]"
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x) or not lo <= x <= hi:
                self.fail(k, f"expected a number{unit} within [{lo}, {hi}], {_got(x)}")
            out.append(float(x))
        if len(set(out)) != len(out):
            self.fail(key, f"expected distinct values, {_got(v)}")
        return tuple(out)


def _seeds(chk: _Check, v: Any) -> tuple[int, ...]:
    from flightctl.study import parse_seeds

    if isinstance(v, bool):
        chk.fail("seeds", f"expected a range A-B, a list or a seed (integers >= 0), {_got(v)}")
    if isinstance(v, int):
        v = str(v)
    if isinstance(v, (list, tuple)) and all(isinstance(x, int) and not isinstance(x, bool) for x in v):
        v = ",".join(map(str, v))
    if not isinstance(v, str):
        chk.fail("seeds", f"expected a range A-B, a list or a seed (integers >= 0), {_got(v)}")
    try:
        seeds = parse_seeds(v)
    except ValueError as exc:
        chk.fail("seeds", str(exc))
    if len(set(seeds)) != len(seeds):
        chk.fail("seeds", f"expected each seed once, {_got(v)}")
    return tuple(seeds)


def validate(raw: Any, source: str, default_name: str = "campaign") -> Campaign:
    """A :class:`Campaign` from a parsed mapping (the file's content); :class:`CampaignError` on anything wrong."""
    from flightctl.simulate import CONFIGS

    chk = _Check(source)
    if not isinstance(raw, dict):
        raise CampaignError(f"{source}: key 'campaign': expected a mapping with keys {', '.join(_KEYS)}, {_got(raw)}")
    for k in raw:
        if k not in _KEYS:
            chk.fail(str(k), f"unknown key; allowed keys: {', '.join(_KEYS)}")
    for k in ("kind", "seeds"):
        if k not in raw:
            chk.fail(k, "missing; expected " + ("one of 'study', 'flight', 'firmware'" if k == "kind" else
                                                "a range A-B, a list or a seed (integers >= 0)"))
    kind = raw["kind"]
    if kind not in KINDS:
        chk.fail("kind", f"expected one of {', '.join(map(repr, KINDS))}, {_got(kind)}")
    name = raw.get("name", default_name)
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\n"):
        chk.fail("name", f"expected a name (no '/', no newline), {_got(name)}")
    configs = tuple(chk.as_list("configs", raw.get("configs", ["kf_sat"])))
    allowed = FLIGHT_CONFIGS if kind in ("flight", "firmware") else tuple(CONFIGS)
    for i, c in enumerate(configs):
        if c not in allowed:
            chk.fail(f"configs[{i}]" if isinstance(raw.get("configs"), list) else "configs",
                     f"expected one of {', '.join(allowed)}" + (" (a flight's estimator is a Kalman filter)"
                                                                 if kind != "study" else "") + f", {_got(c)}")
    if len(set(configs)) != len(configs):
        chk.fail("configs", f"expected distinct configurations, {_got(list(configs))}")
    wind = tuple(chk.as_list("wind", raw.get("wind", ["none"])))
    for i, w in enumerate(wind):
        try:
            parse_wind(w)
        except ValueError as exc:
            chk.fail(f"wind[{i}]" if isinstance(raw.get("wind"), list) else "wind", f"{exc}, {_got(w)}")
    if kind == "firmware":     # PX4 SIH flies its own vehicle in still air with its own sensors
        for k, none in (("wind", ("none",)), ("mass_scale", (1.0,)), ("noise_scale", (1.0,)), ("link", ("none",))):
            v = raw.get(k)
            if v is not None and tuple(v if isinstance(v, list) else [v]) != none:
                chk.fail(k, f"a firmware run flies PX4 SIH's own vehicle, air and sensors over a clean link: "
                            f"expected {none[0]}, {_got(v)}")
    mass = chk.numbers("mass_scale", raw.get("mass_scale", 1.0), 0.1, 10.0)
    if kind == "flight" and mass != (1.0,):
        chk.fail("mass_scale", f"a flight flies the SITL's vehicle, which has no mass mismatch: expected 1.0, "
                               f"{_got(raw['mass_scale'])}")
    noise = chk.numbers("noise_scale", raw.get("noise_scale", 1.0), 0.0, 100.0)
    raw_link = raw.get("link", ["none"])
    links = []
    for i, e in enumerate(chk.as_list("link", raw_link if not isinstance(raw_link, dict) else [raw_link])):
        where = f"link[{i}]" if isinstance(raw_link, list) else "link"
        try:
            links.append(parse_link(e))
        except ValueError as exc:
            chk.fail(where, f"{exc}, {_got(e)}")
    if len(set(links)) != len(links):
        chk.fail("link", f"expected distinct link entries, {_got(raw_link)}")
    if kind != "flight" and links != ["none"]:
        chk.fail("link", f"link faults apply to flights (kind: flight) only: expected none, {_got(raw_link)}")
    duration = raw.get("duration_s")
    if duration is not None:
        if isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= 600:
            chk.fail("duration_s", f"expected a number in s within (0, 600], {_got(duration)}")
        duration = float(duration)
        if kind != "study":
            chk.fail("duration_s", "a flight flies its whole mission (the profile's segments): leave duration_s out")
    profile = raw.get("profile")
    if profile is not None and not isinstance(profile, str):
        chk.fail("profile", f"expected a mission profile's name, {_got(profile)}")
    sets = tuple(chk.as_list("set", raw.get("set", []))) if raw.get("set", []) != [] else ()
    for i, s in enumerate(sets):
        if not isinstance(s, str) or "=" not in s:
            chk.fail(f"set[{i}]", f"expected 'dotted.key=value', {_got(s)}")
    batch = raw.get("batch")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 10000):
        chk.fail("batch", f"expected an integer within [1, 10000], {_got(batch)}")
    return Campaign(name=name.strip(), kind=kind, seeds=_seeds(chk, raw["seeds"]), configs=configs, wind=wind,
                    mass_scale=mass, noise_scale=noise, link=tuple(links), duration_s=duration, profile=profile,
                    set=sets, batch=batch, source=source)


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (YAML); :class:`CampaignError` naming the file, the key and the fault."""
    import yaml

    from flightctl.config import _Loader

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CampaignError(f"{path}: key 'campaign': campaign file not found (expected a YAML mapping)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CampaignError(f"{path}: key 'campaign': cannot read the campaign file: {exc}") from None
    try:
        raw = yaml.load(text, Loader=_Loader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f":{mark.line + 1}:{mark.column + 1}" if mark else ""
        raise CampaignError(f"{path}{where}: key 'campaign': YAML syntax error: {exc.problem or exc}; "
                            "expected a valid YAML mapping") from None
    except yaml.YAMLError as exc:
        raise CampaignError(f"{path}: key 'campaign': YAML error: {exc}") from None
    return validate(raw, str(path), default_name=path.stem)


def campaign_from_options(kind: str, seeds: str, configs: str | None = None, wind: str | None = None,
                          mass_scale: str | None = None, noise_scale: str | None = None,
                          duration_s: float | None = None, profile: str | None = None, sets=(),
                          batch: int | None = None, name: str = "campaign", link: str | None = None) -> Campaign:
    """The one-line form (``flightctl campaign --seeds 1-1000 --wind gust:4 --mass-scale 0.8,1.0,1.2``):
    comma-separated lists, validated as a file would be, errors naming the options."""
    raw: dict[str, Any] = {"name": name, "kind": kind, "seeds": seeds}
    try:
        if configs is not None:
            raw["configs"] = [c.strip() for c in configs.split(",") if c.strip()]
        if wind is not None:
            raw["wind"] = [w.strip() for w in wind.split(",") if w.strip()]
        if mass_scale is not None:
            raw["mass_scale"] = parse_list(mass_scale, "--mass-scale")
        if noise_scale is not None:
            raw["noise_scale"] = parse_list(noise_scale, "--noise-scale")
        if link is not None:     # entries separated by ';' (an entry's faults by ',')
            raw["link"] = [e.strip() for e in link.split(";") if e.strip()]
    except ValueError as exc:
        raise CampaignError(str(exc)) from None
    if duration_s is not None:
        raw["duration_s"] = duration_s
    if profile is not None:
        raw["profile"] = profile
    if sets:
        raw["set"] = list(sets)
    if batch is not None:
        raw["batch"] = batch
    try:
        return validate(raw, "command line")
    except CampaignError as exc:
        # name the option rather than the file key: "--mass-scale" for campaign.mass_scale
        msg = str(exc).replace("command line: key 'campaign.", "option '--")
        raise CampaignError(msg.replace("_", "-", 1) if "option '--" in msg else msg) from None


def scenario_name(spec: dict) -> str:
    """One short label of a run's scenario (everything but the seed), e.g. 'kf_sat wind=gust:4 mass=1.2'."""
    parts = [spec["config"]]
    if spec["wind"] != "none":
        parts.append(f"wind={spec['wind']}")
    if spec["mass_scale"] != 1.0:
        parts.append(f"mass={spec['mass_scale']:g}")
    if spec["noise_scale"] != 1.0:
        parts.append(f"noise={spec['noise_scale']:g}")
    if spec.get("link") not in (None, "none"):
        parts.append(f"link={spec['link']}")
    if spec.get("kind", "study") != "study":
        parts.insert(0, spec["kind"])
    return " ".join(parts)


def expand(c: Campaign) -> list[dict]:
    """Every run of the campaign, as spec dicts (the fields of :data:`SPEC_FIELDS`), seed-major within each
    scenario, scenarios in the order of the matrix."""
    runs = []
    for config, wind, mass, noise, link in itertools.product(c.configs, c.wind, c.mass_scale, c.noise_scale,
                                                             c.link):
        for seed in c.seeds:
            runs.append({"kind": c.kind, "config": config, "seed": int(seed), "wind": wind, "mass_scale": mass,
                         "noise_scale": noise, "link": link, "duration_s": c.duration_s, "profile": c.profile,
                         "set": list(c.set)})
    return runs


def run_key(spec: dict, params_digest: str, code_version: str) -> str:
    """The identity of one run in the results table: a hash of its spec, the effective params and the code
    version (the same run with other params or other code is another run)."""
    text = json.dumps({"spec": spec, "params": params_digest, "code": code_version}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]
