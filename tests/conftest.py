"""Test configuration: float64 everywhere and no implicit rank promotion (diffrax's habit).

x64 is set once here, never flipped inside a test; float32 runs go through a subprocess or
an explicit dtype argument.
"""

import atexit
import os
import shutil
import sys
import tempfile

import pytest

# under pytest-xdist each worker is one process of its own: XLA's CPU thread pools would
# otherwise put every worker on every core, two workers fighting over two cores
if os.environ.get("PYTEST_XDIST_WORKER"):
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "")
        + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
    ).strip()

# the command line keeps compiled programs (fxt_jax.hostconfig.enable_compilation_cache): the
# suite, and every process it starts, shares one fresh folder instead of the user's cache
_CACHE = tempfile.mkdtemp(prefix="fxt-test-xla-cache-")
os.environ["FXT_COMPILATION_CACHE"] = _CACHE
atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")
# this process only reads that folder (its command-line tests would otherwise turn on writing
# every program the rest of the suite compiles, hundreds; one such write aborted jaxlib once)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update(
    "jax_persistent_cache_min_compile_time_secs", float(os.environ.get("FXT_TEST_CACHE_MIN", "1e9"))
)

sys.path.insert(0, os.path.dirname(__file__))


# The slow tier (``-m slow``): long-horizon reference solves, tuner runs, commands in a new
# Python, several processes, and anything that took 3 s or more on 2 cores; property-based
# (hypothesis) sweeps join it wherever they are. ``-m "not slow"`` is the fast tier, which keeps
# a short comparison against the independent reference (test_reference.py's fuzzy-settings
# test). Every test is in exactly one tier; CI runs both. Five fast-tier tests take 3 s or more
# because each is the first to compile what its module's contract needs, and the only one in
# the fast tier to check it: that fuzzy-settings test, the engine's gradient
# (test_gradients_finite_when_an_error_variable_is_exactly_zero), fxt montecarlo's files,
# fxt compare, and the export's numpy Controller against the JAX sampled-data loop (its
# module fixture compiles one saturated sampled rollout). Compiling C is always slow tier.
SLOW = {
    "test_adaptive.py": (
        "test_sampled_data_steps_end_on_t1_in_float32",
        "test_sampled_data_steps_stop_at_every_control_instant_and_match_fixed_rk4",
        "test_a_small_batch_compiles_one_shape_whatever_its_stragglers",
        "test_accepted_and_rejected_steps_are_reported_per_sample",
        "test_divergence_is_detected_per_lane",
        "test_every_accepted_step_across_a_zero_is_on_the_floor_and_bracketed",
        "test_float32_takes_floor_steps_to_t1",
        "test_no_retracing_for_other_numbers",
        "test_refused_where_it_does_not_apply",
        "test_statuses_and_settling_times_match_a_fine_fixed_step",
        "test_stored_trajectory_is_on_the_grid_and_close_to_fixed_steps",
        "test_vmapped_lanes_equal_single_trajectories",
    ),
    "test_controllers.py": (
        "test_gradients_through_each_baseline_are_finite_even_from_rest",
        "test_every_baseline_settles_the_arm_from_its_defaults_in_both_loops",
        "test_cli_controller_switch_and_gain_override",
    ),
    "test_baselines.py": (
        "test_actuator_limit_matches_the_reference",
        "test_adrc_observer_starts_from_the_initial_state",
        "test_adrc_observer_step_with_noise_is_the_zero_order_hold",
        "test_adrc_sampled_loop_without_noise_is_the_exact_zero_order_hold",
        "test_adrc_zero_order_hold_is_stable_where_euler_is_not",
        "test_continuous_loop_matches_the_reference",
        "test_gradients_with_respect_to_the_gains_are_finite",
        "test_robust_arm_sampled_loop_matches_the_reference",
    ),
    "test_cli.py": (
        "test_reproduce_writes_report_and_figures",
        "test_simulate_float32_in_a_subprocess",
        "test_simulate_params_file_and_controller_override",
        "test_simulate_writes_npz_metrics_and_plot",
    ),
    "test_distributed.py": (
        "test_a_process_that_writes_late_does_not_refuse_process_0s_folder",
        "test_a_refused_output_folder_stops_both_processes",
        "test_two_processes_give_one_processs_result",
    ),
    "test_export.py": (
        "test_a_set_that_diverges_at_the_period_is_refused_and_nothing_written",
        "test_an_export_with_a_delay_reproduces_the_jax_loop_and_passes_its_check",
        "test_cli_export_for_a_rig_scenario_and_a_check_that_holds_it_to_its_delay",
        "test_baseline_c_header_reproduces_the_jax_run",
        "test_baseline_headers_compile_warning_free_beside_the_paper_law_any_prefixes",
        "test_cli_export_and_check_a_baseline_double_and_float",
        "test_c_controller_closed_with_the_plant_reproduces_the_jax_run",
        "test_cli_export_and_check_tuned_case1_double_and_float",
        "test_driving_the_header_with_fxt_simulate_states_reproduces_its_controls",
        "test_fmu_keeps_the_fmi_contract",
        "test_header_compiles_warning_free_and_two_prefixes_share_a_program",
    ),
    "test_falsify.py": (
        "test_adversarial_states_climb_and_stay_in_the_box",
        "test_cli_falsify_writes_json_and_figure",
        "test_falsifier_beats_its_random_phase_and_its_worst_case_is_real",
        "test_region_brackets_the_failure_radius_and_its_counterexample_fails",
        "test_with_adaptive_steps_each_ascent_step_is_rescored_by_the_adaptive_solver",
        "test_with_adaptive_steps_a_sampled_scenario_is_rescored_in_its_own_world",
    ),
    "test_imports.py": ("test_importing_the_library_imports_no_plotting_library",),
    "test_montecarlo.py": (
        "test_cli_montecarlo_ball_file_and_perturb_succeed",
        "test_float32_run_batch_matches_float64_statuses",
        "test_library_call_with_finite_time_comparison",
        "test_order_three_plant_through_run_batch_equals_single_rollouts",
        "test_results_do_not_depend_on_chunk_size",
        "test_segments_drop_diverged_samples_without_changing_any_result",
        "test_statuses_and_settling_times_agree_with_independent_reference",
        "test_two_forced_host_devices_equal_one_device",
    ),
    "test_plants.py": (
        "test_a_user_plant_file_runs_through_simulate_montecarlo_and_tune",
        "test_builtin_plant_presets_match_reference",
        "test_montecarlo_and_falsifier_for_order_three",
        "test_set_kappa_from_the_command_line",
        "test_step_gains_and_unseen_constants_match_reference",
    ),
    "test_reference.py": (
        "test_default_integrator_is_within_2e5_of_reference",
        "test_paper_cases_match_reference_over_20s",
        "test_random_unseen_parameters_match_reference",
        "test_third_order_plant_matches_reference",
    ),
    "test_reliability.py": (
        "test_a_reader_that_leaves_early_gets_no_traceback",
        "test_falsify_announces_its_budget_before_the_work",
        "test_a_peer_that_never_comes_is_one_line_after_the_join_timeout",
        "test_ctrl_c_during_teardown_keeps_the_commands_status",
        "test_ctrl_c_exits_130_with_one_line_and_leaves_nothing",
        "test_ctrl_c_from_the_first_line_exits_130_with_one_line",
        "test_ctrl_c_while_joining_exits_130_with_one_line",
        "test_existing_output_is_refused_and_force_replaces_it_whole",
        "test_montecarlo_of_huge_states_reports_the_right_numbers",
        "test_parameter_files_keep_the_contract",
        "test_sampled_data_state_beyond_the_bound_at_t0_diverges_at_t0",
        "test_tune_into_a_new_folder_and_resume_without_checkpoint_keeps_the_force_guard",
    ),
    "test_rig.py": (
        "test_each_knob_and_all_three_agree_with_the_independent_reference",
        "test_gradients_through_every_knob_are_finite_and_the_lag_has_one",
    ),
    "test_scenarios.py": (
        "test_an_actuator_limit_that_never_binds_changes_nothing_beyond_rounding",
        "test_cli_montecarlo_under_a_scenario_breaks_failures_down_by_knob",
        "test_gradients_through_a_saturated_sampled_loop_are_finite",
        "test_noise_is_reproducible_and_independent_of_chunking",
        "test_scenario_semantics_agree_with_the_independent_reference",
    ),
    "test_simulate.py": (
        "test_check_grads_fwd_rev_finite_differences_on_short_horizon",
        "test_checkpoint_placements_give_the_same_value_and_gradient",
        "test_crossing_settling_time_does_not_move_with_the_step",
        "test_divergence_is_detected_reported_and_kept_out_of_gradients",
        "test_grad_of_whole_param_set_is_finite_and_nonzero",
        "test_gradients_finite_at_state_exactly_zero",
        "test_integrators_converge_at_their_order",
        "test_jit_equals_no_jit",
        "test_no_retracing_for_same_shape_new_values",
        "test_not_settled_reports_horizon",
        "test_third_order_plant_runs_and_differentiates",
        "test_vmap_over_parameters_equals_loop",
        "test_vmap_over_x0_equals_loop",
    ),
    "test_structure.py": ("test_one_result_type_with_optional_parts",),
    "test_tuning.py": (
        "test_cli_holdout_integrator_runs_the_check_on_adaptive_steps",
        "test_cli_resume_continues_an_interrupted_run",
        "test_cli_sweep_writes_one_set_per_weight_and_the_front",
        "test_cli_tune_never_presents_a_failure_as_a_result",
        "test_cli_tune_writes_a_parameter_set_simulate_accepts",
        "test_forward_mode_gradient_equals_reverse_mode",
        "test_resume_continues_where_it_stopped",
        "test_resume_with_patience_equals_an_uninterrupted_run",
        "test_soft_settling_tracks_exact_settling_at_the_shipped_band",
        "test_truncated_checkpoint_is_refused",
        "test_tune_takes_the_same_steps_on_two_devices_and_in_reverse_mode_and_traces_once",
        "test_tune_runs_with_worst_case_aggregates",
    ),
}


def pytest_collection_modifyitems(config, items):
    collected = {}
    for item in items:
        name = getattr(item, "originalname", None) or item.name
        collected.setdefault(item.path.name, set()).add(name)
        in_list = name in SLOW.get(item.path.name, ())
        if in_list or getattr(item.obj, "is_hypothesis_test", False):
            item.add_marker(pytest.mark.slow)
    # a renamed test would leave the list and quietly join the fast tier: refuse stale names
    # (unless single tests were asked for by node id, when the rest of a file is not collected)
    if not any("::" in str(arg) for arg in config.args):
        stale = {f: sorted(set(SLOW[f]) - got) for f, got in collected.items() if f in SLOW}
        stale = {f: names for f, names in stale.items() if names}
        if stale:
            raise pytest.UsageError(f"tests/conftest.py SLOW names no such test: {stale}")


# FXT_TEST_CPU_LOG=path: each test's processor time (this process and the commands it ran) is
# appended to path; unlike --durations it hardly moves when other work shares the cores
_CPU_LOG = os.environ.get("FXT_TEST_CPU_LOG")
if _CPU_LOG:

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        before = os.times()
        yield
        after = os.times()
        cpu = sum(after[i] - before[i] for i in range(4))  # user, system, children's both
        with open(_CPU_LOG, "a") as log:
            log.write(f"{cpu:.2f}\t{item.nodeid}\n")


# FXT_TEST_COMPILE_LOG=path: each test's wall time beside the part of it this process spent
# tracing, lowering and compiling programs (JAX's own compile events; commands the test ran in
# a new Python are not counted), appended to path: what sharing compiled programs could save
_COMPILE_LOG = os.environ.get("FXT_TEST_COMPILE_LOG")
if _COMPILE_LOG:
    import time

    from jax import monitoring

    _COMPILE_EVENTS = (
        "/jax/core/compile/jaxpr_trace_duration",
        "/jax/core/compile/jaxpr_to_mlir_module_duration",
        "/jax/core/compile/backend_compile_duration",
    )
    _compile_seconds = [0.0]

    def _count_compile(event, seconds, **_):
        if event in _COMPILE_EVENTS:
            _compile_seconds[0] += seconds

    monitoring.register_event_duration_secs_listener(_count_compile)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _compile_seconds[0] = 0.0
        start = time.perf_counter()
        yield
        wall = time.perf_counter() - start
        with open(_COMPILE_LOG, "a") as log:
            log.write(f"{wall:.2f}\t{_compile_seconds[0]:.2f}\t{item.nodeid}\n")


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs():
    """Drop every compiled program after each test module: a tier keeps hundreds alive
    otherwise, and late in the slow tier XLA's compiler crashed (a segfault, an abort) with
    that much of the process's memory held."""
    yield
    jax.clear_caches()
