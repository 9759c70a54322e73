"""The last module the fork server of a local pool imports (:mod:`.executor`): what the
server imported is frozen out of the cyclic garbage collector (``gc.freeze``), as Python's
documentation advises before forking.

Every worker is forked from the server and inherits its 90 000 objects of numpy, scipy and
the extraction; frozen, the workers' collections do not walk them again (nor write their
pages, which stay shared), and neither does the server's teardown when the build ends (0.3 s
during which the server still held the build's stdout and stderr, issue 18).
"""

import gc

gc.freeze()
