# 8 GPUs, DeepSpeed ZeRO-3 (needs `pip install deepspeed`), e.g. for Llama-3.2-11B-Vision:
# accelerate launch --config_file configs/accelerate/deepspeed_zero3.yaml -m laviplan.cli sft --config ...
compute_environment: LOCAL_MACHINE
distributed_type: DEEPSPEED
deepspeed_config:
  zero_stage: 3
  offload_optimizer_device: none
  offload_param_device: none
  gradient_clipping: 1.0
  zero3_init_flag: true
  zero3_save_16bit_model: true
num_machines: 1
num_processes: 8
mixed_precision: bf16
