"""The bank's user-facing error: every problem with a bank folder or demo file raises it."""

from robots.errors import CompservoError


class BankError(CompservoError):
    """A bank folder or demo file is missing, unreadable or invalid; the message names file and field."""
