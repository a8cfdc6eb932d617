"""The plugin as a user meets it: loaded by entry point, markers declared, options added."""

pytest_plugins = ["pytester"]


def test_plugin_registers_markers_and_options(pytester):
    pytester.makepyfile(
        """
        import pytest

        @pytest.mark.hil_flight
        @pytest.mark.hil_scenario("hover")
        def test_marked(request, hil_fly):
            assert request.config.getoption("--hil-stack-command") == "my-stack --x"
            assert callable(hil_fly)
        """
    )
    res = pytester.runpytest_subprocess("--strict-markers", "--hil-stack-command", "my-stack --x")
    res.assert_outcomes(passed=1)


def test_scenario_fixture_needs_its_marker(pytester):
    pytester.makepyfile(
        """
        def test_unmarked(hil_scenario_flight):
            pass
        """
    )
    res = pytester.runpytest_subprocess()
    res.assert_outcomes(errors=1)
    res.stdout.fnmatch_lines(["*hil_scenario*"])
