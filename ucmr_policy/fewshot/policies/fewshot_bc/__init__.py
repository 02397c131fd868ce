"""The few-shot BC policy (`--policy.type=fewshot_bc`): a frozen representation (EC², R3M, UCMR, ...)
and a BatchNorm + MLP [256, 256] head, trained on 5-25 demonstrations."""

from ucmr_policy.fewshot.policies.fewshot_bc.configuration_fewshot_bc import FewShotBCConfig
from ucmr_policy.fewshot.policies.fewshot_bc.modeling_fewshot_bc import FewShotBCPolicy
from ucmr_policy.fewshot.policies.fewshot_bc.processor_fewshot_bc import make_fewshot_bc_pre_post_processors

__all__ = ["FewShotBCConfig", "FewShotBCPolicy", "make_fewshot_bc_pre_post_processors"]
