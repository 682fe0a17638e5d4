"""One UIO per process: parameter ``observer`` (1..8) selects it; publishes its one
/uio/residual_<observer> exactly as the bank node does (same design, same pairing)."""

from __future__ import annotations

from sil_common.parameters import ParameterError, get_float
from sil_common.ros import run_node
from uio_bank.nodes.bank import BATCH_PERIOD_S, UioBankNode


class UioObserverNode(UioBankNode):

    def __init__(self):
        super().__init__('uio_observer')

    def selected_observers(self, params) -> tuple[int, ...]:
        number = get_float(params, 'observer')
        if number != int(number) or not 1 <= number <= self.design.n_observers:
            raise ParameterError(f'parameter observer: need an integer in '
                                 f'1..{self.design.n_observers}, got {params["observer"]!r}')
        return (int(number),)


def main(args=None):
    return run_node(UioObserverNode, args, batch_period_s=BATCH_PERIOD_S)
