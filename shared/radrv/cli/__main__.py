"""``python -m radrv.cli``: how ``radrv up`` starts its children with the same interpreter."""

from radrv.cli import command

command()
