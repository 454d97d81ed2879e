"""The ``hazestudy`` commands: one module a command, named after it."""
