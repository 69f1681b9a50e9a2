"""XLA flags for the CPU host: added once, never overriding what the user set."""

from fxt_jax.io import hostconfig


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


def test_compilation_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(hostconfig.CACHE_ENV, "off")
    assert hostconfig.compilation_cache_dir() is None
    monkeypatch.setenv(hostconfig.CACHE_ENV, str(tmp_path / "mine"))
    assert hostconfig.compilation_cache_dir() == str(tmp_path / "mine")
    monkeypatch.delenv(hostconfig.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert hostconfig.compilation_cache_dir() == str(tmp_path / "fxt-jax" / "xla")


def test_compilation_cache_not_enabled_where_it_cannot_be_written(monkeypatch, tmp_path):
    import jax

    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", None)
    try:
        blocker = tmp_path / "file"
        blocker.write_text("not a folder")
        monkeypatch.setenv(hostconfig.CACHE_ENV, str(blocker / "xla"))
        assert hostconfig.enable_compilation_cache() is None
        monkeypatch.setenv(hostconfig.CACHE_ENV, "off")
        assert hostconfig.enable_compilation_cache() is None
        assert jax.config.jax_compilation_cache_dir is None
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
