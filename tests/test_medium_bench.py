"""Smoke test of ``hazestudy bench medium`` at a tiny size (figures are not asserted, only sane)."""

from __future__ import annotations

import json
import math

from hazestudy import cli


def test_bench_medium_runs_and_reports(tmp_path, capsys):
    out = tmp_path / "bench.json"
    rc = cli.main(["bench", "medium", "--width", "8", "--spp", "4", "--passes", "2", "--repeats", "1",
                   "--taus", "1", "3", "--json", str(out)])
    assert rc == 0
    res = json.loads(out.read_text())["medium"]
    for cam in ("eye_above", "eye_inside"):
        for name in ("plugin", "plugin_global_majorant", "grid"):
            r = res["throughput"][cam][name]
            assert r["paths_per_s"] > 0 and math.isfinite(r["equal_noise_speedup_vs_grid"])
        assert res["throughput"][cam]["grid"]["time_ratio_vs_grid"] == 1.0
    assert math.isfinite(res["cost_vs_thickness"]["power_law_exponent"])
    assert "paths/CPU-s" in capsys.readouterr().out


def test_bench_unknown_name_is_a_usage_error(capsys):
    assert cli.main(["bench", "nosuch"]) == 2
    assert "unknown benchmark" in capsys.readouterr().err
