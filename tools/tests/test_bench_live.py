"""`python -m tools bench --live`: each setting reaches the engine as LP_NUM_THREADS, the
settings alternate which goes first, and the table's medians and budget column come from the
runs (a stand-in engine that reports what it was given)."""

import json
import stat

from tools import bench_live


def test_settings_alternate_and_reach_the_engine(tmp_path):
    calls = tmp_path / "calls"
    engine = tmp_path / "mrgnet"
    # p99 is 4 ms inline and 12 ms on the pool, plus the call's number, so medians are checkable.
    engine.write_text(f"""#!/bin/sh
n=$(wc -l < {calls} 2>/dev/null || echo 0)
echo "$LP_NUM_THREADS $5" >> {calls}
if [ "$LP_NUM_THREADS" = 0 ]; then p=4; else p=12; fi
p=$((p + n))
echo '{{"adapter": "stand-in", "per_sample": {{"dispatches": 20}}, "by_delay": [{{"delay_s": 0, "latency_ms": {{"p50": 1, "p99": '$p'}}, "age_ms": {{"p99": '$p'}}}}]}}'
""")
    engine.chmod(engine.stat().st_mode | stat.S_IEXEC)
    w = tmp_path / "live.safetensors"
    out = tmp_path / "live.json"
    r = bench_live.bench_live([w], tmp_path, engine, out, 3, "Suturing_B001", log=lambda *_: None)
    pool = str(bench_live.settings()["pool"])
    seen = [line.split()[0] for line in calls.read_text().splitlines()]
    assert seen == ["0", pool, pool, "0", "0", pool]
    rows = {x["setting"]: x for x in r["rows"]}
    # Inline ran as calls 0, 3 and 4: p99 4, 7 and 8, median 7; the pool as 1, 2 and 5.
    assert rows["inline"]["by_delay"][0]["p99_ms"] == 7
    assert rows["pool"]["by_delay"][0]["p99_ms"] == 14
    table = bench_live.live_table(json.loads(out.read_text()))
    assert "| 7.0 | yes |" in table and "| 14.0 | no |" in table


def test_with_a_build_before_the_rounds_alternate_the_two_builds_inline(tmp_path):
    calls = tmp_path / "calls"
    engines = []
    for name, p99 in (("now", 3), ("before", 9)):
        e = tmp_path / name
        e.write_text(f"""#!/bin/sh
echo "{name} $LP_NUM_THREADS" >> {calls}
echo '{{"adapter": "stand-in", "per_sample": {{"dispatches": 20}}, "by_delay": [{{"delay_s": 0, "latency_ms": {{"p50": 1, "p99": {p99}}}, "age_ms": {{"p99": {p99}}}}}]}}'
""")
        e.chmod(e.stat().st_mode | stat.S_IEXEC)
        engines.append(e)
    out = tmp_path / "live.json"
    r = bench_live.bench_live([tmp_path / "w.safetensors"], tmp_path, engines[0], out, 2, "Suturing_B001", log=lambda *_: None, before=engines[1])
    assert calls.read_text().split() == ["now", "0", "before", "0", "before", "0", "now", "0"]
    rows = {x["setting"]: x for x in r["rows"]}
    assert (rows["now"]["by_delay"][0]["p99_ms"], rows["before"]["by_delay"][0]["p99_ms"]) == (3, 9)
    table = bench_live.live_table(json.loads(out.read_text()))
    assert "| this build, inline | 20.0 | 1.00-1.00 | 3.0 | yes |" in table and "| 9.0 | yes |" in table
