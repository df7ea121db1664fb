/* Minimal FMI 2.0 co-simulation host (tests/test_fmu_hosts.py compiles it with `cc`).
 *
 * Usage: fmu_host SPEC_FILE [--delete-before-free] [--uri-extra-slash].  The spec is plain text, one item per line:
 *   <unzipped FMU dir> <modelIdentifier> <guid> <steps> <step size> <np> <ni> <no>
 *   np lines  "<R|I|B|S> <vr> <value>"        parameters, set before initialisation
 *   ni lines  "<vr> <v_0> <v_1> ... <v_steps>" inputs: v_0 in initialisation, v_k before step k
 *   no lines  "<vr>"                           Real outputs to print
 * Prints "t out_1 ... out_no" (%.17g) after initialisation and after every step on stdout; FMU
 * log messages go to stderr.  dlopen, fmi2Instantiate with the resources URI, the steps,
 * fmi2Terminate, fmi2FreeInstance, dlclose; exit 0 only if every call returned fmi2OK.
 * --delete-before-free: delete the unzipped FMU folder after fmi2Terminate, before
 * fmi2FreeInstance, dlclose and exit, as ecos and OMSimulator do with their temporary copy.
 * --uri-extra-slash: the resource URI "file:///<dir>/resources" (dir absolute) as ecos 0.7.2
 * writes it: the FMU then sees its folder as "//<dir>", another spelling of the path the host
 * loaded the binary from. */
#define _XOPEN_SOURCE 700
#include <ftw.h>
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef void *fmi2Component;
typedef unsigned int fmi2ValueReference;
typedef int fmi2Status; /* 0 OK, 1 Warning, 2 Discard, 3 Error, 4 Fatal */
typedef void (*fmi2Logger)(void *, const char *, fmi2Status, const char *, const char *, ...);
typedef struct {
    fmi2Logger logger;
    void *(*allocateMemory)(size_t, size_t);
    void (*freeMemory)(void *);
    void (*stepFinished)(void *, fmi2Status);
    void *componentEnvironment;
} fmi2CallbackFunctions;

static void logger(void *env, const char *name, fmi2Status status, const char *category,
                   const char *message, ...) {
    va_list args;
    (void)env;
    fprintf(stderr, "[%s] status %d %s: ", name, status, category);
    va_start(args, message);
    vfprintf(stderr, message, args);
    va_end(args);
    fputc('\n', stderr);
}

static int remove_entry(const char *path, const struct stat *st, int flag, struct FTW *ftw) {
    (void)st; (void)flag; (void)ftw;
    return remove(path);
}

static void *lib;
static void *sym(const char *name) {
    void *f = dlsym(lib, name);
    if (!f) { fprintf(stderr, "missing symbol %s\n", name); exit(3); }
    return f;
}
#define CHECK(call) do { fmi2Status s_ = (call); if (s_ != 0) { \
    fprintf(stderr, "%s returned status %d\n", #call, s_); return 10 + s_; } } while (0)

int main(int argc, char **argv) {
    char dir[4096], id[256], guid[256], path[8192], uri[8192], kind[4], text[4096];
    int steps, np, ni, no, i, k;
    double h, t = 0.0;
    FILE *spec;
    int delete_before_free = 0, uri_extra_slash = 0, bad_option = 0;
    for (i = 2; i < argc; i++) {
        if (strcmp(argv[i], "--delete-before-free") == 0) delete_before_free = 1;
        else if (strcmp(argv[i], "--uri-extra-slash") == 0) uri_extra_slash = 1;
        else bad_option = 1;
    }
    if (argc < 2 || bad_option || !(spec = fopen(argv[1], "r"))) {
        fprintf(stderr, "usage: fmu_host SPEC [--delete-before-free] [--uri-extra-slash]\n");
        return 2;
    }
    if (fscanf(spec, "%4095s %255s %255s %d %lf %d %d %d", dir, id, guid, &steps, &h, &np, &ni, &no) != 8)
        return 2;
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) { fprintf(stderr, "dlopen failed: %s\n", dlerror()); return 4; }
    fmi2Component (*instantiate)(const char *, int, const char *, const char *,
                                 const fmi2CallbackFunctions *, int, int) = sym("fmi2Instantiate");
    fmi2Status (*setup)(fmi2Component, int, double, double, int, double) = sym("fmi2SetupExperiment");
    fmi2Status (*enter_init)(fmi2Component) = sym("fmi2EnterInitializationMode");
    fmi2Status (*exit_init)(fmi2Component) = sym("fmi2ExitInitializationMode");
    fmi2Status (*set_real)(fmi2Component, const fmi2ValueReference *, size_t, const double *) = sym("fmi2SetReal");
    fmi2Status (*set_int)(fmi2Component, const fmi2ValueReference *, size_t, const int *) = sym("fmi2SetInteger");
    fmi2Status (*set_bool)(fmi2Component, const fmi2ValueReference *, size_t, const int *) = sym("fmi2SetBoolean");
    fmi2Status (*set_str)(fmi2Component, const fmi2ValueReference *, size_t, const char *const *) = sym("fmi2SetString");
    fmi2Status (*get_real)(fmi2Component, const fmi2ValueReference *, size_t, double *) = sym("fmi2GetReal");
    fmi2Status (*do_step)(fmi2Component, double, double, int) = sym("fmi2DoStep");
    fmi2Status (*terminate)(fmi2Component) = sym("fmi2Terminate");
    void (*free_instance)(fmi2Component) = sym("fmi2FreeInstance");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    snprintf(uri, sizeof uri, uri_extra_slash ? "file:///%s/resources" : "file://%s/resources", dir);
    fmi2Component c = instantiate("c_host", 1 /* fmi2CoSimulation */, guid, uri, &callbacks, 0, 1);
    if (!c) { fprintf(stderr, "fmi2Instantiate failed\n"); return 5; }
    CHECK(setup(c, 0, 0.0, 0, 0, 0.0));
    for (i = 0; i < np; i++) {
        fmi2ValueReference vr;
        if (fscanf(spec, "%3s %u %4095[^\n]", kind, &vr, text) != 3) return 2;
        if (kind[0] == 'R') { double v = strtod(text, NULL); CHECK(set_real(c, &vr, 1, &v)); }
        else if (kind[0] == 'I' || kind[0] == 'B') { int v = atoi(text);
            CHECK(kind[0] == 'I' ? set_int(c, &vr, 1, &v) : set_bool(c, &vr, 1, &v)); }
        else { const char *v = text; CHECK(set_str(c, &vr, 1, &v)); }
    }
    CHECK(enter_init(c));
    fmi2ValueReference *in_vr = calloc(ni + 1, sizeof *in_vr), *out_vr = calloc(no + 1, sizeof *out_vr);
    double *in_v = calloc((size_t)(ni + 1) * (steps + 1), sizeof *in_v), *out_v = calloc(no + 1, sizeof *out_v);
    for (i = 0; i < ni; i++) {
        if (fscanf(spec, "%u", &in_vr[i]) != 1) return 2;
        for (k = 0; k <= steps; k++) if (fscanf(spec, "%lf", &in_v[k * ni + i]) != 1) return 2;
    }
    for (i = 0; i < no; i++) if (fscanf(spec, "%u", &out_vr[i]) != 1) return 2;
    fclose(spec);
    for (k = 0; k <= steps; k++) {
        for (i = 0; i < ni; i++) CHECK(set_real(c, &in_vr[i], 1, &in_v[k * ni + i]));
        if (k == 0) CHECK(exit_init(c));
        else { CHECK(do_step(c, t, h, 1)); t = k * h; }
        CHECK(get_real(c, out_vr, no, out_v));
        printf("%.17g", t);
        for (i = 0; i < no; i++) printf(" %.17g", out_v[i]);
        printf("\n");
        fflush(stdout); /* the lines so far survive a crash at exit */
    }
    CHECK(terminate(c));
    if (delete_before_free && nftw(dir, remove_entry, 16, FTW_DEPTH | FTW_PHYS) != 0) {
        fprintf(stderr, "could not delete %s\n", dir);
        return 6;
    }
    free_instance(c);
    dlclose(lib);
    free(in_vr); free(out_vr); free(in_v); free(out_v);
    return 0;
}
