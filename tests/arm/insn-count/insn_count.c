/*
 * A QEMU TCG plugin that counts guest instructions and reports the running count at markers.
 *
 * Every executed translation block adds its instruction count to one counter (an exec callback
 * per block; one vCPU, so no atomics). A marker is the AArch64 instruction `hint #0x55`
 * (encoding 0xd5032abf), which executes as a NOP on hardware: the guest places one where a
 * phase starts or ends (wrist's `count` program does, around each select_action tick), and the
 * plugin prints "wrist-mark N COUNT" for the N-th marker executed, COUNT being the instructions
 * of the blocks entered so far (exact to within the length of the marker's own block). Only
 * the few plugin API functions used are declared here, with the types of QEMU's plugin API
 * version 7 (QEMU 11: callbacks carry user data, translation and exit callbacks no plugin id).
 *
 * Build: gcc -shared -fPIC -O2 -o libinsn_count.so insn_count.c  (tests/arm/count.sh does)
 * Use:   qemu-system-aarch64 ... -plugin ./libinsn_count.so
 */
#include <inttypes.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

typedef uint64_t qemu_plugin_id_t;
struct qemu_plugin_tb;
struct qemu_plugin_insn;
typedef struct qemu_info_t qemu_info_t;
typedef void (*vcpu_udata_cb)(unsigned int vcpu_index, void *userdata);
typedef void (*udata_cb)(void *userdata);
typedef void (*tb_trans_cb)(struct qemu_plugin_tb *tb, void *userdata);
enum cb_flags { CB_NO_REGS = 0 };

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, tb_trans_cb cb, void *userdata);
void qemu_plugin_register_vcpu_tb_exec_cb(struct qemu_plugin_tb *tb, vcpu_udata_cb cb,
                                          enum cb_flags flags, void *userdata);
void qemu_plugin_register_vcpu_insn_exec_cb(struct qemu_plugin_insn *insn, vcpu_udata_cb cb,
                                            enum cb_flags flags, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
struct qemu_plugin_insn *qemu_plugin_tb_get_insn(const struct qemu_plugin_tb *tb, size_t idx);
size_t qemu_plugin_insn_data(const struct qemu_plugin_insn *insn, void *dest, size_t len);
size_t qemu_plugin_insn_size(const struct qemu_plugin_insn *insn);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, udata_cb cb, void *userdata);
void qemu_plugin_outs(const char *string);

/* The API version this plugin is written against (QEMU refuses a plugin outside its range). */
__attribute__((visibility("default"))) int qemu_plugin_version = 7;

static uint64_t insns;
static uint64_t marks;

static void on_tb(unsigned int vcpu, void *n)
{
    (void)vcpu;
    insns += (uint64_t)(uintptr_t)n;
}

static void on_mark(unsigned int vcpu, void *unused)
{
    char line[80];
    (void)vcpu;
    (void)unused;
    snprintf(line, sizeof line, "wrist-mark %" PRIu64 " %" PRIu64 "\n", marks++, insns);
    qemu_plugin_outs(line);
}

static void on_translate(struct qemu_plugin_tb *tb, void *unused)
{
    size_t n = qemu_plugin_tb_n_insns(tb);
    (void)unused;
    qemu_plugin_register_vcpu_tb_exec_cb(tb, on_tb, CB_NO_REGS, (void *)(uintptr_t)n);
    for (size_t i = 0; i < n; i++) {
        struct qemu_plugin_insn *insn = qemu_plugin_tb_get_insn(tb, i);
        uint32_t word = 0;
        if (qemu_plugin_insn_size(insn) == 4 &&
            qemu_plugin_insn_data(insn, &word, sizeof word) == 4 && word == 0xd5032abfu) {
            qemu_plugin_register_vcpu_insn_exec_cb(insn, on_mark, CB_NO_REGS, NULL);
        }
    }
}

static void on_exit(void *unused)
{
    char line[80];
    (void)unused;
    snprintf(line, sizeof line, "wrist-insns %" PRIu64 "\n", insns);
    qemu_plugin_outs(line);
}

__attribute__((visibility("default"))) int qemu_plugin_install(qemu_plugin_id_t id,
                                                               const qemu_info_t *info,
                                                               int argc, char **argv)
{
    (void)info;
    (void)argc;
    (void)argv;
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate, NULL);
    qemu_plugin_register_atexit_cb(id, on_exit, NULL);
    return 0;
}
