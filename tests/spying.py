"""A spy for tests: replace a module's function by one that calls it and records what it returned."""
from __future__ import annotations


def record_returns(monkeypatch, module, name: str) -> list:
    """Patch ``module.name`` (undone by ``monkeypatch`` after the test) so that every call goes to the
    real function and appends its return value to the list returned here."""
    returned = []
    real = getattr(module, name)

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        returned.append(out)
        return out

    monkeypatch.setattr(module, name, spy)
    return returned
