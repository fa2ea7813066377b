import os

from hypothesis import HealthCheck, settings

# Derandomised everywhere: the same examples on every machine and every run.
settings.register_profile("ci", derandomize=True, deadline=None, max_examples=60,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("dev", derandomize=False, deadline=None, max_examples=200,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def pytest_configure(config):
    config.addinivalue_line("markers", "shared_data(*paths): reads the measured data of "
                            "../shared/data; skipped without it, a failure when CI is set")


def pytest_runtest_setup(item):
    marker = item.get_closest_marker("shared_data")
    if marker is not None:
        from .shared_data import require_shared_data

        require_shared_data(*marker.args)
