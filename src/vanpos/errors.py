"""The one exception type for a user's mistake: it names the file, line, field and what was expected (and
its one kind, :class:`FilterDiverged`, for a run whose state left the finite numbers)."""


class VanposInputError(ValueError):
    """Bad input from a user: a file, a configuration value or a command-line argument.

    The command line prints it as one line, never a traceback.

    Parameters
    ----------
    message : what is wrong and what was expected.
    path : the file at fault, if any.
    line : 1-based line number in that file, if known.
    field : the key or column at fault, if any.
    """

    def __init__(self, message, path=None, line=None, field=None):
        self.path = None if path is None else str(path)
        self.line = line
        self.field = field
        self.reason = message
        super().__init__(self._format())

    def _format(self):
        where = []
        if self.path is not None:
            where.append(self.path if self.line is None else f"{self.path}:{self.line}")
        elif self.line is not None:
            where.append(f"line {self.line}")
        if self.field is not None:
            where.append(f"'{self.field}'")
        return (": ".join([" ".join(where), self.reason]) if where else self.reason)


class FilterDiverged(VanposInputError):
    """The filter's state is no longer finite, or its covariance no longer a covariance (a variance not finite
    or negative): the input contradicts itself beyond what the model carries (units, axes, lever arms or
    sigmas). A moving start's heading hypotheses catch it for the wrong one."""
