"""The golden sample streams (see README.md).

tools_v0/ holds reference scripts for the pre-refactor code: never collected, never linted."""

collect_ignore = ["tools_v0"]
