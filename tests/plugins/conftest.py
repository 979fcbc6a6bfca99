"""The example plug-in's tests run in their own pytest session (this folder's pytest.ini
makes it the rootdir), as a third-party package's would; kickbench's own session does
not collect them (without this folder on sys.path the plug-in is not registered there)."""
from pathlib import Path

HERE = Path(__file__).resolve().parent


def pytest_ignore_collect(collection_path, config):
    if config.rootpath != HERE:
        return True
    return None
