"""Anatomy of intention-MOBIL's remaining collisions: who hit the ego, what the intentions said, and
whether any single lane decision could have avoided it (issue 12, section 3's "find out why").

For every collision episode of ``intention-mobil`` (state ground_truth, replay traffic) in the
per-episode files of ``benchmarks/information_value.py`` (one per ego placement), the episode is
replayed deterministically (the same reset seed, scenario and ego slot) and per collision:

1. the cause, the other vehicle, and in which of the ego's six neighbour slots it was in the
   seconds before;
2. the warning: for a cut-in, the first decision at which the ground-truth intention of the other
   vehicle (P of the change toward the ego's lane >= intention-MOBIL's ``p_min``, with TTLC <= its
   ``ttlc_max``, and without the TTLC bound) flagged the manoeuvre, in seconds before the contact; for
   a rear-end by a follower, its speed difference, gap and time to collision 5, 3 and 1 s before;
3. counterfactuals: for each decision in the last ``--window`` s (every ``--stride``-th), the recorded
   actions up to it, then a forced left or right change (where the action mask allows it) and
   intention-MOBIL afterwards; and "keep lane from there on". Recorded: the collision avoided, or a new
   one instead (cause, fault).

Replaying the recorded actions is checked to reproduce the collision (same time, cause, vehicle).

    python benchmarks/collision_anatomy.py [--episodes-dir results/information_value] [--placements replace,insert]
        [--window 6] [--stride 1] [--workers 2] [--markdown results/collision_anatomy.md]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from highd2sumo.atomic import atomic_file
from pdrl.envs.rules import IntentionMOBIL
from pdrl.sim import geometry
from pdrl.sim.geometry import SLOTS

METHOD = "intention-mobil/ground_truth"
ACTION_NAMES = {0: "keep", 1: "left", 2: "right"}
_P_RIGHT, _P_LEFT, _TTLC = 1, 2, 3


@dataclass(frozen=True)
class Task:
    placement: str
    episode: int
    scenario: str
    ego_id: int
    seed: int
    window: float
    stride: int
    recorded_time: float
    """The episode's duration and cause in the per-episode file: the replay must reproduce them."""
    recorded_cause: str


_ENV: dict[str, Any] = {}


def _env(placement: str) -> Any:
    """This process's env for ``placement`` (libsumo: one simulation per process, so one env at a time)."""
    if placement not in _ENV:
        for old in list(_ENV):
            _ENV.pop(old).close()
        from pdrl.experiments.evaluate import make_env

        _ENV[placement] = make_env("pdrl/Highway-v0", {"ego_placement": placement, "scenario": "synthetic",
                                                       "traffic": "replay", "state": "ground_truth",
                                                       "split": "test"})
    return _ENV[placement]


def _row_of(hw: Any, vid: int) -> int:
    w = hw.live_world()
    rows = np.flatnonzero(hw.scn.ids[w.o_vidx] == vid)
    return int(rows[0]) if len(rows) else -1


def _snapshot(hw: Any, other: int | None) -> dict[str, Any]:
    """What the ego sees at a decision, and where the vehicle ``other`` (HighD id) is."""
    w = hw.live_world()
    _, ids, _ = hw.neighbour_ids()
    snap: dict[str, Any] = {"time": w.time - w.start_time, "lane": int(w.lane), "v": float(w.v),
                            "mask": hw.action_masks().tolist(), "slot": None, "present": False,
                            "blind": bool(w.x - w.ego_len - hw.scn.stretch[0] < IntentionMOBIL.blind_zone)}
    if other is None:
        return snap
    hit = np.flatnonzero(ids == other)
    snap["slot"] = SLOTS[int(hit[0])] if len(hit) else None
    row = _row_of(hw, other)
    if row < 0:
        return snap
    o_lane = geometry.lane_of(float(w.o_y[row]), w.lanes)
    front = float(w.o_x[row]) > w.x - w.ego_len / 2
    gap = (float(w.o_x[row] - w.o_len[row]) - w.x) if front else (w.x - w.ego_len - float(w.o_x[row]))
    f = hw.intentions(np.array([row]))[0]
    rel = o_lane - int(w.lane)  # +1: it is one lane left of the ego
    p_toward = float(f[_P_RIGHT] if rel == 1 else f[_P_LEFT] if rel == -1 else math.nan)
    snap.update({"present": True, "o_lane": o_lane, "front": front, "gap": gap, "o_v": float(w.o_speed[row]),
                 "p_toward": p_toward, "ttlc": float(f[_TTLC]), "p": f.tolist()})
    return snap


def play(env: Any, task: Task, prefix: list[int], forced: int | None = None, keep_after: bool = False,
         other: int | None = None, trace: bool = False) -> tuple[list[int], dict[str, Any], list[dict[str, Any]]]:
    """One episode: the actions ``prefix``, then ``forced`` (if any), then intention-MOBIL (or keep lane
    with ``keep_after``). Returns the actions taken, the final info and (``trace``) a snapshot per decision."""
    hw = env.unwrapped
    env.reset(seed=task.seed, options={"scenario": task.scenario, "ego_id": task.ego_id})
    policy = IntentionMOBIL()
    actions: list[int] = []
    snaps: list[dict[str, Any]] = []
    extra: dict[str, Any] = {}
    i = 0
    while True:
        if trace:
            snaps.append(_snapshot(hw, other))
        if i < len(prefix):
            a = prefix[i]
        elif i == len(prefix) and forced is not None:
            a = forced
            extra["mobil_safe"] = _safe(hw, a)
        elif keep_after:
            a = 0
        else:
            a = int(policy.act(hw))
        actions.append(a)
        _, _, terminated, truncated, info = env.step(a)
        i += 1
        if terminated or truncated:
            return actions, {**info, **extra}, snaps
        if i > 100_000:
            raise RuntimeError(f"{task}: episode did not end")


def _safe(hw: Any, action: int) -> str:
    """Whether intention-MOBIL would be allowed the change ``action`` now, whatever its incentive: "ok";
    "blind" (the ego is still in the blind zone at the stretch start, where MOBIL never changes); "unsafe"
    (its safety checks on its intention view reject it: a vehicle alongside, under 4 s TTC to the target
    lane's front or rear, or the new follower's deceleration beyond b_safe)."""
    w = hw.live_world()
    rule = IntentionMOBIL(threshold=-1e9, bias_left=0.0)
    if w.x - w.ego_len - hw.scn.stretch[0] < rule.blind_zone:
        return "blind"
    mask = np.array([True, action == 1, action == 2]) & hw.action_masks()
    idx, _, gaps = hw.neighbour_ids()
    return "ok" if rule.choose(hw, mask, *rule.view(hw, idx, gaps)) == action else "unsafe"


def _outcome(info: dict[str, Any], ref: dict[str, Any]) -> dict[str, Any]:
    same = bool(info["collision"]) and info["other_id"] == ref["other_id"] and info["cause"] == ref["cause"]
    return {"collision": bool(info["collision"]), "cause": info["cause"], "other_id": info["other_id"],
            "at_fault": info["at_fault"], "end": info["end"], "time": float(info["time"]), "same": same,
            "avoided": not info["collision"], "mobil_safe": info.get("mobil_safe")}


def analyse(task: Task) -> dict[str, Any]:
    env = _env(task.placement)
    t0 = time.perf_counter()
    actions, info, _ = play(env, task, [])
    if not info["collision"]:
        raise RuntimeError(f"{task}: replaying intention-MOBIL gives no collision ({info['end']})")
    ref = {"other_id": info["other_id"], "cause": info["cause"], "time": float(info["time"])}
    other = int(info["other_id"])
    again, info2, snaps = play(env, task, actions, other=other, trace=True)
    reproduced = (abs(ref["time"] - task.recorded_time) < 1e-6 and ref["cause"] == task.recorded_cause
                  and again == actions and bool(info2["collision"]) and info2["other_id"] == ref["other_id"]
                  and info2["cause"] == ref["cause"] and abs(float(info2["time"]) - ref["time"]) < 1e-9)
    T = ref["time"]
    n = len(actions)
    # --- slots and warning
    slots_seen = sorted({s["slot"] for s in snaps if s["slot"] and T - s["time"] <= 5.0 + 1e-9})
    last_slot = next((s["slot"] for s in reversed(snaps) if s["slot"]), None)
    p_min, ttlc_max = IntentionMOBIL.p_min, IntentionMOBIL.ttlc_max
    warn_flag = warn_p = None
    warn_blind = False
    for s in snaps:
        if not s["present"] or not np.isfinite(s.get("p_toward", math.nan)):
            continue
        if warn_p is None and s["p_toward"] >= p_min:
            warn_p = T - s["time"]
        if warn_flag is None and s["p_toward"] >= p_min and s["ttlc"] <= ttlc_max:
            warn_flag, warn_blind = T - s["time"], s["blind"]
    at: dict[str, Any] = {}
    for sec in (5, 3, 1):
        s = min(snaps, key=lambda s: abs((T - s["time"]) - sec))
        if abs((T - s["time"]) - sec) > 0.25 or not s["present"]:
            at[sec] = None
            continue
        dv = (s["o_v"] - s["v"]) if not s["front"] else (s["v"] - s["o_v"])  # closing speed
        at[sec] = {"dv": dv, "gap": s["gap"], "ttc": None if s["gap"] <= 0 else s["gap"] / dv if dv > 0 else math.inf,
                   "same_lane": s["o_lane"] == s["lane"], "front": s["front"]}
    # --- counterfactuals
    cfs = []
    for i in range(n):
        before = T - snaps[i]["time"]
        if before > task.window + 1e-9 or (n - 1 - i) % task.stride:
            continue
        mask = snaps[i]["mask"]
        for a in (1, 2):
            if not mask[a] or actions[i] == a:
                continue
            _, inf, _ = play(env, task, actions[:i], forced=a)
            cfs.append({"decision": i, "before": before, "action": ACTION_NAMES[a], **_outcome(inf, ref)})
        if any(x != 0 for x in actions[i:]):
            _, inf, _ = play(env, task, actions[:i], keep_after=True)
            cfs.append({"decision": i, "before": before, "action": "keep-on", **_outcome(inf, ref)})
    return {"placement": task.placement, "episode": task.episode, "scenario": task.scenario,
            "ego_id": task.ego_id, "seed": task.seed, "cause": ref["cause"], "other_id": other, "time": T,
            "decisions": n, "reproduced": reproduced, "lane_changes": int(info["lane_changes"]),
            "actions": "".join("KLR"[a] for a in actions), "slots_5s": slots_seen, "last_slot": last_slot,
            "warn_flag": warn_flag, "warn_p": warn_p, "warn_blind": warn_blind, "at": at, "cfs": cfs,
            "last_change_s": _last_change(actions, snaps, T), "seconds": time.perf_counter() - t0,
            "snaps": snaps}


def _last_change(actions: list[int], snaps: list[dict[str, Any]], T: float) -> float | None:
    """Seconds before the contact at which the ego last started a lane change (None: it never did)."""
    for i in range(len(actions) - 1, -1, -1):
        a = actions[i]
        if a and snaps[i]["mask"][a]:
            return T - snaps[i]["time"]
    return None


# --- report ---------------------------------------------------------------------------------------


def _f(x: float | None, fmt: str = ".1f") -> str:
    if x is None:
        return "–"
    return "∞" if math.isinf(x) else format(x, fmt)


def _at(d: dict[str, Any] | None) -> str:
    if d is None:
        return "–"
    where = "alongside" if d["gap"] <= 0 else ("ahead" if d["front"] else "behind") + f" {d['gap']:.1f} m"
    lane = "same lane" if d["same_lane"] else "next lane"
    return f"{where} ({lane}), closing {d['dv']:+.1f} m/s" + ("" if d["ttc"] is None else f", TTC {_f(d['ttc'])} s")


def avoiding(r: dict[str, Any], actions: tuple[str, ...] = ("left", "right")) -> list[dict[str, Any]]:
    return [c for c in r["cfs"] if c["action"] in actions and c["avoided"]]


def markdown(results: list[dict[str, Any]], args: argparse.Namespace, elapsed: float) -> str:
    lines = [
        f"Measured with `python benchmarks/collision_anatomy.py --window {args.window:g} --stride {args.stride}` "
        f"on the collision episodes of intention-MOBIL (ground truth, replay traffic) of "
        f"`benchmarks/information_value.py`'s runs (1,000 episodes per placement, seed 0), {elapsed:.0f} s on "
        f"{args.workers} cores. Replaying intention-MOBIL reproduced the collision of the per-episode file "
        f"(time, cause) and replaying its recorded actions reproduced it again (time, cause, vehicle): {sum(r['reproduced'] for r in results)} of {len(results)}.",
        "",
        "Counterfactuals: at each decision in the last "
        f"{args.window:g} s before the contact (every {'' if args.stride == 1 else f'{args.stride}th '}decision,"
        " 0.4 s apart), the recorded actions up to it, then one forced left or right change (where the action "
        "mask allows: no change under way, the lane exists), then intention-MOBIL again; and keeping the lane "
        "from that decision on. \"Avoided\" means the episode then ends without any collision; a different "
        "collision instead is counted as \"new\". Warning: the first decision at which the other vehicle's "
        f"ground-truth P(change toward the ego's lane) >= {IntentionMOBIL.p_min:g} with TTLC <= "
        f"{IntentionMOBIL.ttlc_max:g} s (intention-MOBIL's flag; in brackets without the TTLC bound), in "
        "seconds before the contact. An avoiding change marked * is one that intention-MOBIL's safety checks "
        "(no vehicle alongside, 4 s TTC to the target lane's front and rear, the new follower's safe deceleration, "
        "on its intention view) reject at that decision, ° one made in its 80 m blind zone at the stretch start. At 5/3/1 s: closing speed, bumper gap and time to collision of the other "
        "vehicle.",
        "",
        "| placement | episode | scenario / ego | cause | other | slot (last 5 s) | ego's last change (s before) "
        "| warning (s before) | at 5 s | at 3 s | at 1 s | avoided by a forced change (s before: action) "
        "| new collision instead | keep lane from t |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        ok = avoiding(r)
        new = [c for c in r["cfs"] if c["action"] in ("left", "right") and c["collision"] and not c["same"]]
        keep = [c for c in r["cfs"] if c["action"] == "keep-on"]
        keep_s = ("–" if not keep else
                  f"avoids at {', '.join(_f(c['before']) for c in keep if c['avoided'])} s" if any(
                      c["avoided"] for c in keep) else f"never ({len(keep)} tried)")
        tried = len([c for c in r["cfs"] if c["action"] in ("left", "right")])
        ok_s = (", ".join(f"{c['before']:.1f}: {c['action']}{'' if c['mobil_safe'] == 'ok' else '*' if c['mobil_safe'] == 'unsafe' else '°'}"
                          for c in ok) if ok
                else f"none ({tried} tried)")
        new_s = (", ".join(f"{c['before']:.1f} {c['action']}: {c['cause']} ({'ego' if c['at_fault'] else 'other'})"
                           for c in new) or "–")
        warn = "–" if r["warn_p"] is None else f"{_f(r['warn_flag'])} ({_f(r['warn_p'])})"
        lines.append(
            f"| {r['placement']} | {r['episode']} | {r['scenario']} / {r['ego_id']} | {r['cause']} | {r['other_id']} "
            f"| {', '.join(r['slots_5s']) or '–'} | {_f(r['last_change_s'])} | {warn} | {_at(r['at'][5])} "
            f"| {_at(r['at'][3])} | {_at(r['at'][1])} | {ok_s} | {new_s} | {keep_s} |")
    lines += ["", "### Summary", ""]
    for placement in dict.fromkeys(r["placement"] for r in results):
        rs = [r for r in results if r["placement"] == placement]
        lines.append(f"**{placement}** ({len(rs)} collisions: "
                     + ", ".join(f"{c} {n}" for c, n in pd.Series([r['cause'] for r in rs]).value_counts().items())
                     + ")")
        lines.append("")
        for cause in dict.fromkeys(r["cause"] for r in rs):
            cr = [r for r in rs if r["cause"] == cause]
            av = [r for r in cr if avoiding(r)]
            latest = [min(c["before"] for c in avoiding(r)) for r in av]
            earliest = [max(c["before"] for c in avoiding(r)) for r in av]
            by = pd.Series([c["action"] for r in av for c in avoiding(r)]).value_counts()
            neighbour = sum(1 for r in cr if r["slots_5s"])
            line = (f"- {cause}: {len(av)} of {len(cr)} avoidable by one forced lane change in the last "
                    f"{args.window:g} s")
            if av:
                line += (f" (avoiding changes started up to {max(earliest):.1f} s before the contact, the latest "
                         f"{min(latest):.1f}-{max(latest):.1f} s before (median {np.median(latest):.1f}); "
                         f"avoiding decisions by action: " + ", ".join(f"{a} {n}" for a, n in by.items()) + ")")
            safe = sum(1 for r in av if any(c["mobil_safe"] == "ok" for c in avoiding(r)))
            why = pd.Series([c["mobil_safe"] for r in av for c in avoiding(r)]).value_counts()
            safe_at = [c["before"] for r in av for c in avoiding(r) if c["mobil_safe"] == "ok"]
            line += f"; {safe} of them by a change intention-MOBIL's safety checks accept"
            if safe_at:
                line += f" (at {min(safe_at):.1f}-{max(safe_at):.1f} s before the contact)"
            if av:
                line += (" (avoiding changes that MOBIL would be allowed / its safety checks reject / in the blind "
                         f"zone: {why.get('ok', 0)} / {why.get('unsafe', 0)} / {why.get('blind', 0)})")
            line += f"; {len(cr) - len(av)} unavoidable by any single lane change tried"
            keep_ok = sum(1 for r in cr if any(c["action"] == "keep-on" and c["avoided"] for c in r["cfs"]))
            line += f"; keeping the lane from some decision on avoids {keep_ok}"
            line += f"; the other vehicle was one of the six neighbours in the last 5 s in {neighbour}"
            if cause == "cut_in":
                w = [r["warn_flag"] for r in cr if r["warn_flag"] is not None]
                wp = [r["warn_p"] for r in cr if r["warn_p"] is not None]
                line += (f"; the intention flagged the cut-in (P >= {IntentionMOBIL.p_min:g}, TTLC <= "
                         f"{IntentionMOBIL.ttlc_max:g} s) in {len(w)} of {len(cr)}"
                         + (f", {min(w):.1f}-{max(w):.1f} s before the contact (median {np.median(w):.1f})" if w
                            else "")
                         + f"; at the flag the ego was still in MOBIL's {IntentionMOBIL.blind_zone:g} m blind zone "
                         f"(no change allowed) in {sum(r['warn_blind'] for r in cr if r['warn_flag'] is not None)}"
                         + (f"; P >= {IntentionMOBIL.p_min:g} at any TTLC {min(wp):.1f}-{max(wp):.1f} s before" if wp
                            else ""))
            else:
                flagged = [r for r in cr if r["warn_p"] is not None]
                line += (f"; the other vehicle's intention flagged a change into the ego's lane in {len(flagged)}"
                         + (f" ({', '.join(str(r['episode']) for r in flagged)}: "
                            + ", ".join(f"{_f(r['warn_flag'])} ({_f(r['warn_p'])}) s before" for r in flagged) + ")"
                            if flagged else ""))
                for sec in (5, 3, 1):
                    vals = [r["at"][sec] for r in cr if r["at"][sec] is not None]
                    ttc = [v["ttc"] for v in vals if v["ttc"] is not None]
                    if vals:
                        line += (f"; at {sec} s: closing {min(v['dv'] for v in vals):+.1f} to "
                                 f"{max(v['dv'] for v in vals):+.1f} m/s"
                                 + (f", TTC {_f(min(ttc))}-{_f(max(ttc))} s" if ttc else "")
                                 + f" ({len(vals)} present)")
            lines.append(line + ".")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes-dir", default="results/information_value",
                    help="folder of information_value.py's cells (replay__PLACEMENT__ground_truth/episodes.csv)")
    ap.add_argument("--placements", default="replace,insert")
    ap.add_argument("--window", type=float, default=6.0, help="counterfactual decisions in the last W s")
    ap.add_argument("--stride", type=int, default=1, help="every STRIDE-th decision (counted back from the last)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--limit", type=int, default=None, help="at most this many collisions per placement")
    ap.add_argument("--markdown", default=None)
    ap.add_argument("--json", default=None, help="every result (with the per-decision traces) as JSON")
    args = ap.parse_args(argv)
    tasks = []
    for placement in args.placements.split(","):
        df = pd.read_csv(Path(args.episodes_dir) / f"replay__{placement}__ground_truth" / "episodes.csv")
        df = df[(df["method"] == METHOD) & df["collision"]].sort_values("episode")
        if args.limit:
            df = df.head(args.limit)
        tasks += [Task(placement, int(r.episode), str(r.scenario), int(r.ego_id), int(r.episode_seed),
                       args.window, args.stride, float(r.duration_s), str(r.cause)) for r in df.itertuples()]
    t0 = time.perf_counter()
    if args.workers > 1:
        with mp.get_context("fork").Pool(args.workers, maxtasksperchild=None) as pool:
            results = pool.map(analyse, tasks, chunksize=1)
    else:
        results = [analyse(t) for t in tasks]
    elapsed = time.perf_counter() - t0
    text = markdown(results, args, elapsed)
    print(text)
    if args.markdown:
        with atomic_file(Path(args.markdown)) as fh:
            fh.write(text + "\n")
    if args.json:
        import json

        with atomic_file(Path(args.json)) as fh:
            json.dump(results, fh, indent=1, default=str)
    bad = [r for r in results if not r["reproduced"]]
    if bad:
        print(f"NOT REPRODUCED: {[(r['placement'], r['episode']) for r in bad]}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
