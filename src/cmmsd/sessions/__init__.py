"""Learning sessions: what a real machine's logs taught, kept across runs.

Domain logic, not a file format: the session's state and history, the stability guard
of the controller it writes, and its recovery and locking (``cmmsd.io`` holds the
formats and the atomic files it uses)."""

from .session import (Session, SessionError, SessionSettings, ingest, open_session, save,
                      write_parameters)

__all__ = ["Session", "SessionError", "SessionSettings", "ingest", "open_session", "save",
           "write_parameters"]
