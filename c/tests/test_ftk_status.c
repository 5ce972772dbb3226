/*
 * Unit tests of ftk_status.c: status descriptions, the version and the ABI check.
 *
 * Also built against the float library (with FTK_USE_FLOAT), and once as a float
 * program linked to the double library (FTK_TEST_ABI_MISMATCH): FTK_ABI_CHECK() must
 * then fail. The test calls no function that takes an ftk_real, so the mismatched
 * build is safe to run.
 */
#include "ftk_test.h"

static void test_status_values(void)
{
    /* non-negative: valid outputs; negative: errors */
    CHECK(FTK_OK == 0 && FTK_FALLBACK == 1);
    CHECK(FTK_ERR_NULL == -1 && FTK_ERR_NONFINITE == -2 && FTK_ERR_RANGE == -3 && FTK_ERR_TIME == -4);
    CHECK(FTK_ERR_OVERFLOW == -5 && FTK_ERR_REFERENCE == -6 && FTK_ERR_CAPACITY == -7);
    CHECK(FTK_ERR_THREAD == -8 && FTK_ERR_ABI == -9 && FTK_ERR_BUDGET == -10);
}

static void test_status_strings(void)
{
    int s;
    const char *unknown = ftk_status_string((ftk_status)-99);
    CHECK(strcmp(unknown, "unknown status") == 0);
    CHECK(strcmp(ftk_status_string((ftk_status)2), "unknown status") == 0);
    CHECK(strcmp(ftk_status_string(FTK_OK), "ok") == 0);
    /* every status has its own description */
    for (s = FTK_ERR_BUDGET; s <= FTK_FALLBACK; ++s) {
        int t;
        const char *text = ftk_status_string((ftk_status)s);
        CHECK(text != NULL && strlen(text) > 0 && strcmp(text, unknown) != 0);
        for (t = FTK_ERR_BUDGET; t < s; ++t) {
            CHECK(strcmp(text, ftk_status_string((ftk_status)t)) != 0);
        }
    }
}

static void test_version(void)
{
    char expected[32];
    snprintf(expected, sizeof expected, "%d.%d.%d", FTK_VERSION / 10000, FTK_VERSION / 100 % 100, FTK_VERSION % 100);
    CHECK(strcmp(ftk_version(), expected) == 0);
    CHECK(FTK_VERSION == FTK_VERSION_MAJOR * 10000 + FTK_VERSION_MINOR * 100 + FTK_VERSION_PATCH);
    CHECK(FTK_VERSION_MINOR < 100 && FTK_VERSION_PATCH < 100);
    printf("ftk_version() = %s, sizeof(ftk_real) = %u\n", ftk_version(), (unsigned)sizeof(ftk_real));
}

static void test_abi_check(void)
{
    const size_t other = sizeof(ftk_real) == sizeof(double) ? sizeof(float) : sizeof(double);
#ifdef FTK_TEST_ABI_MISMATCH
    /* this program's ftk_real is float, the library's double */
    CHECK_STATUS(FTK_ABI_CHECK(), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION, other), FTK_OK);
#else
    CHECK_STATUS(FTK_ABI_CHECK(), FTK_OK);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION, sizeof(ftk_real)), FTK_OK);
    /* the wrong ftk_real size, as from a program built the other way (FTK_USE_FLOAT) */
    CHECK_STATUS(ftk_abi_check(FTK_VERSION, other), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION, 0), FTK_ERR_ABI);
    /* another major version, or a program built against a newer header */
    CHECK_STATUS(ftk_abi_check(FTK_VERSION + 10000, sizeof(ftk_real)), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION - 10000, sizeof(ftk_real)), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION + 1, sizeof(ftk_real)), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(FTK_VERSION + 100, sizeof(ftk_real)), FTK_ERR_ABI);
    CHECK_STATUS(ftk_abi_check(-1, sizeof(ftk_real)), FTK_ERR_ABI);
    /* an older minor or patch version of the same major is served */
    CHECK_STATUS(ftk_abi_check(FTK_VERSION_MAJOR * 10000, sizeof(ftk_real)), FTK_OK);
#endif
}

int main(void)
{
    test_status_values();
    test_status_strings();
    test_version();
    test_abi_check();
    return ftk_test_finish("test_ftk_status");
}
