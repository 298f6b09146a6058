"""The envelope's geometry checks, before anything moves: spool radius, spool turns, the
tension the current limit can make (kt x I / r), the plan's peak tension; the default
current limit derived from the tension limit so a default run is never refused; rig.json's
keys for them."""
from __future__ import annotations

import pytest

from stringfold.planner import EXIT_BAD_INPUT
from stringfold.rig import SafetyEnvelope, Winch
from stringfold.rig.envelope import DEFAULT_MAX_TENSION_N, GeometryError
from stringfold.rig.registers import CURRENT_UNIT_MA
from stringfold.rig.rig_config import RigConfig, RigConfigError, config_from_dict
from stringfold.rig.winch import XM430_KT_NM_PER_A


def test_a_0_1_mm_spool_is_refused_naming_the_limit_with_exit_code_2():
    cfg = RigConfig().with_overrides(spool_radius_mm=0.1)  # what --spool-radius 0.1 gives
    winches = cfg.winches(3)
    with pytest.raises(GeometryError, match=r"servo 1: a spool radius of 0\.1 mm \(at home\) "
                                            r"is beyond the sane spool radii 3\.\.60 mm "
                                            r"\(min_spool_radius_mm") as exc:
        cfg.envelope_for(winches)
    assert exc.value.exit_code == EXIT_BAD_INPUT and "nothing moved" in str(exc.value)
    with pytest.raises(GeometryError, match="spool radius of 75 mm"):
        SafetyEnvelope().check_geometry([Winch(1, 0, 75.0)])
    # the range is configurable
    SafetyEnvelope(min_spool_radius_mm=0.05, max_reel_mm=5, max_payout_mm=0,
                   max_tension_n=50).check_geometry([Winch(1, 0, 0.1)])


@pytest.mark.parametrize("radius_mm", [3.0, 10.0, 25.0, 60.0])
def test_a_default_run_is_never_refused_for_tension_and_pulls_at_most_the_limit(radius_mm):
    env = SafetyEnvelope().check_geometry([Winch(1, 0, radius_mm), Winch(2, 1, 10.0)])
    assert env.current_derived and env.max_tension_n == DEFAULT_MAX_TENSION_N
    for w in (Winch(1, 0, radius_mm), Winch(2, 1, 10.0)):
        pull = env.tension_n_at(w)  # kt I / r at the smallest radius of the travel
        assert pull <= env.max_tension_n
    # the lowest winch's current, within one current unit of the limit's tension
    smallest = min(radius_mm, 10.0)
    assert env.current_limit_ma == pytest.approx(
        DEFAULT_MAX_TENSION_N * smallest / XM430_KT_NM_PER_A, abs=CURRENT_UNIT_MA)
    # a 10 mm spool: 15 N x 10 mm / 1.78 N m/A = 84 mA, 31 units (not the 178 N of 1 A)
    assert SafetyEnvelope().current_limit_ma == pytest.approx(31 * CURRENT_UNIT_MA)


def test_a_current_limit_that_pulls_harder_than_the_tension_limit_is_refused():
    with pytest.raises(GeometryError, match=r"servo 2: current limit 1000 mA pulls 178\.26 N on "
                                            r"a 10 mm radius .* is beyond max_tension_n = 100 N"):
        SafetyEnvelope(current_limit_ma=1000, max_tension_n=100).check_geometry(
            [Winch(1, 0, 60.0), Winch(2, 1)])  # 29.7 N on the 60 mm spool is fine
    with pytest.raises(GeometryError, match=r"beyond max_tension_n = 15 N; lower current_limit_ma"):
        SafetyEnvelope(current_limit_ma=1000).check_geometry([Winch(1, 0)])
    ok = SafetyEnvelope(current_limit_ma=1000, max_tension_n=200)
    assert ok.check_geometry([Winch(2, 1)]).current_limit_ma == 1000  # given: kept
    # a calibrated winch: kt and holding current i0 (I - i0 pulls)
    cal = Winch(1, 0, 10.0, kt_nm_per_a=1.2, holding_current_ma=30.0)
    env = SafetyEnvelope(max_tension_n=6.0).check_geometry([cal])
    assert env.current_limit_ma == pytest.approx(30 + 6.0 * 9.5 / 1.2, abs=CURRENT_UNIT_MA)
    assert env.tension_n_at(cal) <= 6.0


def test_more_turns_than_the_spool_holds_or_a_build_up_past_the_range_is_refused():
    with pytest.raises(GeometryError, match=r"servo 1: reeling max_reel_mm = 400 mm takes 21\.2 "
                                            r"turns of a 3 mm spool is beyond max_spool_turns = 20"):
        SafetyEnvelope(max_reel_mm=400).check_geometry([Winch(1, 0, 3.0)])
    SafetyEnvelope(max_reel_mm=400, max_spool_turns=25).check_geometry([Winch(1, 0, 3.0)])
    thick = Winch(1, 0, 55.0, growth_mm_per_turn=10.0)  # a thick cord building up fast
    with pytest.raises(GeometryError, match=r"spool radius of 6\d\.\d+ mm \(reeled in\)"):
        SafetyEnvelope(max_reel_mm=200).check_geometry([thick])


def test_a_plan_that_needs_more_tension_than_the_envelope_gives_is_refused():
    env = SafetyEnvelope().check_geometry([Winch(1, 0), Winch(2, 1)])
    need = env.check_tension([4.7, 9.3], [0, 1], [Winch(1, 0), Winch(2, 1)], ["L1", "L2"])
    assert list(need) == [4.7, 9.3]
    with pytest.raises(GeometryError, match=r"servo 2: the plan's peak tension on L2, 19\.30 N "
                                            r"\(plan.json peak_tension_n\), is beyond "
                                            r"max_tension_n = 15 N"):
        env.check_tension([4.7, 19.3], [0, 1], [Winch(1, 0), Winch(2, 1)], ["L1", "L2"])
    low = SafetyEnvelope(current_limit_ma=30).check_geometry([Winch(1, 0)])
    with pytest.raises(GeometryError, match=r"the fold would stall: raise current_limit_ma"):
        low.check_tension([9.3], [0], [Winch(1, 0)])
    assert env.check_tension(None, [0], [Winch(1, 0)]).size == 0  # a plan without tensions


def test_rig_json_sets_the_geometry_limits_and_names_a_bad_one():
    cfg = config_from_dict({"envelope": {"max_tension_n": 8.0, "min_spool_radius_mm": 1.0,
                                         "max_spool_turns": 40}, "spool_radius_mm": 2.0})
    env = cfg.envelope_for(cfg.winches(2))
    assert env.max_tension_n == 8.0 and env.tension_n_at(cfg.winches(1)[0]) <= 8.0
    with pytest.raises(RigConfigError, match="envelope.max_tension_n"):
        config_from_dict({"envelope": {"max_tension_n": -1}}, "rig.json")
    with pytest.raises(ValueError, match="min_spool_radius_mm 9 is above max_spool_radius_mm 5"):
        config_from_dict({"envelope": {"min_spool_radius_mm": 9, "max_spool_radius_mm": 5}})


def test_an_xl430_without_a_current_limit_is_refused_when_its_stall_pulls_too_hard():
    from stringfold.rig.registers import Model

    env = SafetyEnvelope()
    winches = [Winch(1, 0), Winch(2, 1)]
    env.check_models({1: Model.XM430_W350, 2: Model.XM430_W350}, winches)
    with pytest.raises(GeometryError, match=r"servo 2: its XL430-W250 has no current limit "
                                            r"and stalls at 150 N on a 10 mm radius is beyond "
                                            r"max_tension_n = 15 N"):
        env.check_models({1: Model.XM430_W350, 2: Model.XL430_W250}, winches)
