"""The report's bookkeeping (the report itself is a benchmark: `planetsim report`)."""

from sim.report.tables import Row, pareto, table


def test_pareto_front_keeps_only_undominated_settings():
    rows = [
        Row("g", name, error, seconds, {})
        for name, error, seconds in [
            ("a", 1e-2, 1.0),
            ("b", 1e-3, 2.0),
            ("c", 2e-3, 3.0),
            ("d", 1e-4, 4.0),
            ("e", 1e-2, 0.5),
        ]
    ]
    assert [r.setting for r in pareto(rows)] == ["b", "d", "e"]


def test_table_marks_the_front():
    rows = [Row("g", "fast", 1e-2, 0.1, {"n": 3}), Row("g", "slow and worse", 2e-2, 0.2, {"n": 4})]
    text = table(rows, "error", [("n", "n")])
    assert "| fast * | 1.000e-02 | 0.100 | 3 |" in text and "| slow and worse | 2.000e-02 |" in text


def test_convergence_slope_is_the_fitted_order():
    """A first-order error in the spacing (e ~ N^(-1/3)) fits a slope of -1/3 and an order 1."""
    from sim.report.convergence import Point, order, slope

    points = [Point("p", "plain", n, 1.0, 0.5 * n ** (-1.0 / 3.0), 0.0) for n in (1000, 8000, 64000)]
    assert abs(slope(points) + 1.0 / 3.0) < 1e-12
    assert abs(order(points) - 1.0) < 1e-12  # the spacing halves from point to point
    assert slope(points[:1]) != slope(points[:1])  # NaN: one point has no slope


def test_convergence_table_keeps_its_columns():
    """A measure written with |...| is escaped, so each row keeps the header's ten cells; the
    ladder's second figure is listed beside the error."""
    from sim.problems.problem import Ladder
    from sim.report.convergence import Point, slope_table

    ladder = Ladder("none.toml", ({},), ({},), lambda s: 0.0, "|rho / 64 - 1|", secondary=("|r / r_s - 1|", None))
    points = [Point("p", "plain", n, 1.0, 1.0 / n, 0.0, 0.5 / n) for n in (1000, 8000)]
    header, _, row = slope_table(points, {"p": ladder}).splitlines()

    def cells(line):  # an escaped bar is inside a cell
        return len(line.replace("\\|", "").split("|")) - 2

    assert cells(row) == cells(header) == 10
    assert "\\|r / r_s - 1\\|: 0.0005 / 6.25e-05" in row


def test_results_json_has_one_record_per_row_and_point(tmp_path):
    """report/results.json: every row and convergence point becomes a record with its metric,
    value, particles and wall time; what was not measured (NaN) is null, so the file is strict
    JSON that other programs read back."""
    import json

    from sim.problems.problem import Ladder
    from sim.report.convergence import Point
    from sim.report.results import records, write

    gravity = [Row("gravity", "planetsim theta=0.7 quadrupole", 1e-3, 0.2, {"p99": 4e-3, "interactions": float("nan")})]
    precision = [Row("precision", "f32: Sod L1 density", 2e-3, 1.5, {"steps": 40})]
    verification = [
        Row("verify", "sedov", 0.05, 9.0, {"particles": 4096, "steps": 300, "measure": "|r / r_s - 1|"}),
        Row("verify", "kh", 0.4, 99.0, {"particles": 9152, "steps": 1076, "measure": "rate", "scheme": "remix"}),
    ]
    ladder = Ladder("none.toml", ({},), ({},), lambda s: 0.0, "L1 density", secondary=("shock position", None))
    points = [Point("sod", "plain", n, 1.0 + n / 1e4, 1.0 / n, 1e-6, 0.5 / n) for n in (1000, 8000)]
    entries = records(
        {"gravity": (gravity, 20000), "sph": ([], 5000)}, precision, verification, points, {"sod": ladder}
    )
    write(tmp_path / "results.json", entries)
    back = json.loads((tmp_path / "results.json").read_text())["records"]

    assert back == entries and len(back) == 1 + 1 + 2 + 2
    first = back[0]
    assert (first["section"], first["problem"], first["metric"]) == (
        "gravity",
        "Plummer sphere",
        "RMS relative force error",
    )
    assert (first["value"], first["particles"], first["wall_time_s"]) == (1e-3, 20000, 0.2)
    assert first["extra"] == {"p99": 4e-3, "interactions": None}
    assert (back[1]["scheme"], back[1]["problem"], back[1]["particles"]) == ("f32", "Sod L1 density", None)
    assert (back[2]["metric"], back[2]["particles"], back[2]["extra"]) == ("|r / r_s - 1|", 4096, {"steps": 300})
    assert (back[2]["scheme"], back[3]["scheme"], back[3]["extra"]) == ("", "remix", {"steps": 1076})
    sod = [r for r in back if r["section"] == "convergence"]
    assert [(r["scheme"], r["particles"], r["value"]) for r in sod] == [("plain", 1000, 1e-3), ("plain", 8000, 1.25e-4)]
    assert sod[1]["metric"] == "L1 density" and sod[1]["extra"] == {
        "max_abs_energy_error": 1e-6,
        "shock position": 6.25e-05,
    }
    assert not list(tmp_path.glob(".*.partial"))  # written whole, under its final name only
