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
