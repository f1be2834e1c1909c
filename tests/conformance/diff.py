"""Compare the imitation's facts with the firmware's, against the checked-in list of accepted differences.

An accepted-differences file (``accepted/<personality>.yaml``) maps each fact key to the value the
imitation gives, the value the firmware gives, and why the difference is accepted::

    autopilot_version.flight_sw_version:
      imitation: 4.5.0 official
      firmware: 4.7.0 dev
      reason: the imitation reports the version whose behaviour it copies

:func:`check` returns the problems, each one line:

- a difference that is not listed (``new difference``);
- a listed difference whose values are no longer the listed ones (``changed difference``);
- a listed key that no longer differs (``stale entry``: the imitation was fixed, delete the entry);
- an entry without a reason.

A fact missing on one side counts as the value ``absent`` (:data:`ABSENT`).
"""

from __future__ import annotations

from pathlib import Path

import yaml

ABSENT = "absent"
ACCEPTED_DIR = Path(__file__).resolve().parent / "accepted"


def differences(imitation: dict, firmware: dict) -> dict:
    """Every key whose value differs: key -> (imitation value, firmware value), sorted by key.

    Parameters
    ----------
    imitation, firmware : dict
        Facts from :func:`tests.conformance.probe.probe`, key -> value.
    """
    out = {}
    for key in sorted(set(imitation) | set(firmware)):
        a, b = imitation.get(key, ABSENT), firmware.get(key, ABSENT)
        if a != b:
            out[key] = (a, b)
    return out


def load_accepted(path: Path) -> dict:
    """An accepted-differences file as key -> {imitation, firmware, reason}; an empty file is ``{}``."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a mapping of fact keys, got {type(data).__name__}")
    return data


def check(imitation: dict, firmware: dict, accepted: dict) -> list:
    """The problems of one comparison (empty when the imitation conforms up to the accepted list).

    Parameters
    ----------
    imitation, firmware : dict
        The two probes' facts.
    accepted : dict
        key -> {"imitation": value, "firmware": value, "reason": text}.

    Returns
    -------
    list of str
        One line per problem, sorted by key.
    """
    diffs = differences(imitation, firmware)
    problems = []
    for key, (a, b) in diffs.items():
        entry = accepted.get(key)
        if entry is None:
            problems.append(f"new difference {key}: imitation {a!r}, firmware {b!r} "
                            f"(fix the imitation, or add it to the accepted list with a reason)")
        elif (entry.get("imitation"), entry.get("firmware")) != (a, b):
            problems.append(f"changed difference {key}: now imitation {a!r}, firmware {b!r}; listed as "
                            f"imitation {entry.get('imitation')!r}, firmware {entry.get('firmware')!r}")
    for key, entry in accepted.items():
        if key not in diffs:
            v = imitation.get(key, ABSENT)
            problems.append(f"stale entry {key}: both give {v!r} now; remove it from the accepted list")
        if not isinstance(entry, dict) or not str(entry.get("reason") or "").strip():
            problems.append(f"entry {key} has no reason")
    return sorted(problems)


def accepted_entries(imitation: dict, firmware: dict, reasons: dict | None = None) -> dict:
    """The accepted-list entries that would make ``check`` pass (for writing a first list, or after a
    deliberate change): every difference, with the reason from ``reasons`` or ``TODO``."""
    reasons = reasons or {}
    return {k: {"imitation": a, "firmware": b, "reason": reasons.get(k, "TODO")}
            for k, (a, b) in differences(imitation, firmware).items()}


def dump_accepted(entries: dict, header: str = "") -> str:
    """YAML text of an accepted list, sorted by key, one block per entry (merge-friendly)."""
    lines = [header.rstrip() + "\n"] if header else []
    for key in sorted(entries):
        lines.append(yaml.safe_dump({key: entries[key]}, sort_keys=False, width=110, allow_unicode=True))
    return "".join(lines)
