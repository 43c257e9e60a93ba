"""The one family of wmr_sym's errors: :class:`Error`, the base of every exception the
runtime raises for a user's mistake (and for a run that stops), with one subclass per
area. Each message is one line naming the argument or field and its value; the CLI maps
the family to exit codes (2 for a mistake, 3 for a run that stopped, 1 for a damaged
install). ``except wmr_sym.Error`` catches them all.

========================  ==================================================  ==========
area                      class (where)                                       CLI exit
========================  ==================================================  ==========
settings, paths, output   ``InputError``, ``OutputError`` (model.checks)      2
robots, function names    ``RobotError``, ``UnknownFunctionError`` (loader)   2
a function's p            ``ParameterError`` (loader; an ArgumentError)       2
generated files           ``GeneratedFileError`` (model.loader)               1
scenarios, arguments      ``ScenarioError`` (loop.errors)                     2
sweeps                    ``SweepSpecError`` (run.sweep)                      2
studies                   ``StudyError`` (studies.spec)                       2
a run that stopped        ``DivergenceError`` (loop.errors)                   3
========================  ==================================================  ==========

Each subclass also derives from the built-in it always was (``ValueError`` or
``RuntimeError``), so older ``except ValueError`` code keeps working.
"""

from __future__ import annotations


class Error(Exception):
    """Base of every wmr_sym error; ``str(err)`` is one line, ``err.source`` the file it
    came from ("" when none)."""

    def __init__(self, message: object = "", source: str = ""):
        super().__init__(" ".join(str(message).split()))  # always one line
        self.source = source

    def __str__(self) -> str:  # the message itself, also for the KeyError subclasses
        return str(self.args[0]) if self.args else ""
