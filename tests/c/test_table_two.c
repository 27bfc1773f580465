/* Two exported tables (--prefix left, --prefix right) in one program, each defined here once and
 * used from tests/c/test_table_two_user.c.  Prints both CRC checks and a value of each. */
#include <stdio.h>

#define LEFT_TABLE_IMPLEMENTATION
#include "left_table.h"
#define RIGHT_TABLE_IMPLEMENTATION
#include "right_table.h"

long two_tables_user(void);

int main(void)
{
    printf("left=%d right=%d rows=%ld,%ld wheels=%d,%d user=%ld\n", left_table_check(),
           right_table_check(), (long)LEFT_TABLE_ROWS, (long)RIGHT_TABLE_ROWS, LEFT_TABLE_WHEELS,
           RIGHT_TABLE_WHEELS, two_tables_user());
    return left_table_check() && right_table_check() ? 0 : 1;
}
