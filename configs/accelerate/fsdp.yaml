# 8 GPUs, FSDP2 (torch fully_shard) for the VLM trainers (sft, rft):
#   accelerate launch --config_file configs/accelerate/fsdp.yaml -m laviplan.cli sft --config configs/laviplan/qwen2vl_7b_sft.yaml
# Change num_processes to the number of GPUs. Each decoder layer and vision block (the model's
# _no_split_modules) is one FSDP unit; the full state dict is gathered on rank 0 when saving, so
# final/ is a normal save_pretrained folder.
# GPU only: accelerate 1.16 enables FSDP only on GPU-like devices. On a machine without one it
# would run this launch as unsharded CPU DDP, so laviplan refuses it there (exit 2); on the CPU use
# cpu_2proc.yaml.
compute_environment: LOCAL_MACHINE
distributed_type: FSDP
num_machines: 1
num_processes: 8
mixed_precision: bf16
fsdp_config:
  fsdp_version: 2
  fsdp_auto_wrap_policy: TRANSFORMER_BASED_WRAP
  fsdp_reshard_after_forward: true
  fsdp_offload_params: false
  fsdp_state_dict_type: FULL_STATE_DICT
  fsdp_cpu_ram_efficient_loading: true
  fsdp_activation_checkpointing: false
