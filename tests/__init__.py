"""pendid's tests, one package per package of pendid (tests/<subpackage>/ mirrors pendid/<subpackage>/)."""
