"""XLA flags for the CPU host: added once, never overriding what the user set."""

from fxt_jax import hostconfig


def test_configure_adds_device_count_and_keeps_user_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_enable_fast_math=false")
    flags = hostconfig.configure(3)
    assert flags.startswith("--xla_cpu_enable_fast_math=false")
    assert "--xla_force_host_platform_device_count=3" in flags
    assert (
        hostconfig.configure(5) == flags
    )  # idempotent: nothing added twice, the first count stays
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    assert "device_count=3" not in hostconfig.configure(3)


def test_ynn_flag_only_for_the_jaxlib_that_knows_it(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "")
    monkeypatch.setattr(hostconfig, "_jaxlib_has_ynn_flag", lambda: False)
    assert hostconfig.YNN_OFF not in hostconfig.configure()
    monkeypatch.setattr(hostconfig, "_jaxlib_has_ynn_flag", lambda: True)
    assert hostconfig.configure().split() == [hostconfig.YNN_OFF]
    mine = "--xla_cpu_experimental_ynn_fusion_type=LIBRARY_FUSION_TYPE_ELTWISE"
    monkeypatch.setenv("XLA_FLAGS", mine)
    assert hostconfig.configure().split() == [mine]  # the user's choice wins
