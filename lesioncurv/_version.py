"""The package version, one literal kept equal to pyproject.toml's (tests/test_startup.py).

Not read from the installed metadata: ``importlib.metadata`` costs about 0.1 s
of every ``import lesioncurv`` (it imports the email parser and scans every
installed distribution).
"""

__version__ = "0.1.0"
