"""A plugin entry point used by test_registry: tries to take a core source name."""


def register(reg):
    reg.sources.add("msr", object)
